"""3D Gaussian splats: a pure-PyTorch rasteriser (CPU path, same call as gsplat's ``rasterization`` for the
arguments we use), the trainer (gsplat's densification strategy), quality metrics and .ply export."""
