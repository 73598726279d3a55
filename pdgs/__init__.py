"""PD-GS: phoneme-driven Gaussian Splatting talking heads.

`pdgs` holds what the trainer and the player share (Gaussian clouds, the PLY format, cameras,
errors); `pdgs.trainer` is the PyTorch side, `pdgs.player` the torch-free wgpu side.
"""

__version__ = "0.1.0"
