"""Differentiable Gaussian splatting in plain PyTorch (CPU or CUDA): the trainer's renderer and
the reference the WGSL player is tested against."""

from pdgs.trainer.render.renderer import RenderOutput, cloud_tensors, render, render_cloud

__all__ = ["RenderOutput", "cloud_tensors", "render", "render_cloud"]
