"""Exponential smoothing of leader readings (GELLO smooths its joint readings the same way)."""

import numpy as np


class ExponentialSmoother:
    """`y_t = alpha * x_t + (1 - alpha) * y_{t-1}`; the first sample after `reset` passes through unchanged."""

    def __init__(self, alpha: float):
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"smoothing alpha must be in (0, 1] (1 = no smoothing), got {alpha}")
        self.alpha = alpha
        self._state: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the history: the next sample is returned as is."""
        self._state = None

    def __call__(self, sample: np.ndarray) -> np.ndarray:
        sample = np.asarray(sample, dtype=np.float64)
        if self._state is None or self._state.shape != sample.shape:
            self._state = sample.copy()
        else:
            self._state = self.alpha * sample + (1.0 - self.alpha) * self._state
        return self._state.copy()
