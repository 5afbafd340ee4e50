"""Point features computed from camera images (``dino``: DINOv2 patch features lifted onto the point cloud)."""
