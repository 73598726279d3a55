"""PD-GS: phoneme-driven Gaussian Splatting talking heads.

`pdgs` holds what every wing shares (Gaussian clouds, the PLY format, cameras, errors, the bundle
format, audio features, phonemes); `pdgs.trainer` is the PyTorch side, `pdgs.player` the torch-free
wgpu side, `pdgs.shaders` the WGSL stages, `pdgs.eval` the measurements above both.
"""

from pathlib import Path as _Path

__version__ = "0.1.0"

# In the source tree the wings are folders beside this one (trainer/, player/, shaders/, eval/) and
# installed they sit inside it. Python started in the repository root imports this source folder
# rather than the installed package; extending the search path to the repository keeps
# `pdgs.player` & co. importable there too (the same code as installed, one commit).
_repo = _Path(__file__).resolve().parent.parent
if (_repo / "pyproject.toml").is_file() and (_repo / "player" / "__init__.py").is_file():
    __path__.append(str(_repo))  # noqa: F821 - a package's own __path__
del _Path, _repo
