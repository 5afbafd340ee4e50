"""Encoder for the proprioceptive state vector."""

from torch import Tensor, nn

from lerobot_hemidiff.encoders.input_checks import check_input


class StateEncoder(nn.Module):
    """Identity on the state (the Diffusion Policy default) or a small MLP.

    Args:
        state_dim: size of `observation.state`.
        feature_dim: output size of the MLP Linear -> ReLU -> Linear; None passes the state through unchanged.
    """

    def __init__(self, state_dim: int, feature_dim: int | None = None):
        super().__init__()
        if state_dim < 1:
            raise ValueError(f"StateEncoder needs state_dim >= 1, got {state_dim}")
        self.state_dim = state_dim
        if feature_dim is None:
            self.net = nn.Identity()
            self.output_dim = state_dim
        else:
            self.net = nn.Sequential(
                nn.Linear(state_dim, feature_dim), nn.ReLU(), nn.Linear(feature_dim, feature_dim)
            )
            self.output_dim = feature_dim

    def forward(self, state: Tensor) -> Tensor:
        """(B, state_dim) -> (B, output_dim)."""
        check_input("StateEncoder", "state", state, ("B", self.state_dim))
        return self.net(state)
