"""HemiDiff: compositional multimodal diffusion policy for bimanual manipulation (LeRobot plugin)."""
