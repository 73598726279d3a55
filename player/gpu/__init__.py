"""The player's wgpu compute renderer for Gaussian splats (WGSL shaders in pdgs.shaders)."""
