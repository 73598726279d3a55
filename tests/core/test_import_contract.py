"""The import graph's nevers, read from the source of every module (module level and inside
functions, plain and relative imports, importlib.import_module("...") with a literal name):

  - the player and the GPU code (player/, shaders/) never import the trainer (pdgs.trainer,
    including preparation, pdgs.trainer.prepare), the evaluation wing (pdgs.eval) or torch;
  - the shared package (pdgs/) imports nothing of the wings above it (pdgs.trainer, pdgs.player,
    pdgs.shaders, pdgs.eval) and no torch, since the player imports it;
  - the trainer never imports the evaluation wing, which sits above it;
  - the scale wing (scale/) runs the commands, never the trainer's or evaluation's internals or torch.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from media import REPO

# source folder -> the package it is installed as (pyproject.toml's package-dir)
WINGS = {"pdgs": "pdgs", "trainer": "pdgs.trainer", "player": "pdgs.player", "shaders": "pdgs.shaders",
         "eval": "pdgs.eval", "scale": "pdgs.scale"}
TORCH = ("torch", "torchvision", "torchaudio")
NEVER = {
    "player": ("pdgs.trainer", "pdgs.eval", *TORCH),
    "shaders": ("pdgs.trainer", "pdgs.eval", *TORCH),
    "pdgs": ("pdgs.trainer", "pdgs.player", "pdgs.shaders", "pdgs.eval", *TORCH),
    "trainer": ("pdgs.eval",),
    # scale/ runs the commands (as Ray tasks, the CLIs' own processes) and pdgs-serve's server,
    # never the trainer's or the evaluation's internals, and no torch in a Serve replica
    "scale": ("pdgs.trainer", "pdgs.eval", *TORCH),
}


def module_name(folder: str, path: Path) -> str:
    """Installed dotted name of a source file, e.g. player/gpu/sort.py -> pdgs.player.gpu.sort."""
    parts = list(path.relative_to(REPO / folder).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([WINGS[folder], *parts])


def imported_modules(source: str, module: str, is_package: bool = False) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in `source`, anywhere in the tree: `import a.b`,
    `from a import b` (as a and a.b, since b may be a submodule), relative imports resolved against
    `module`, and importlib.import_module / __import__ calls with a literal name."""
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            found.append((node.lineno, prefix))
            found += [(node.lineno, f"{prefix}.{alias.name}") for alias in node.names if alias.name != "*"]
        elif isinstance(node, ast.Call):
            fn = node.func
            name = fn.attr if isinstance(fn, ast.Attribute) else fn.id if isinstance(fn, ast.Name) else ""
            if name in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant) \
                    and isinstance(node.args[0].value, str):
                found.append((node.lineno, node.args[0].value))
    return found


def violations(source: str, module: str, never: tuple[str, ...], is_package: bool = False) -> list[str]:
    """`line: name` of each import of a module in `never` (or below one)."""
    return [f"{line}: {name}" for line, name in imported_modules(source, module, is_package)
            if any(name == n or name.startswith(n + ".") for n in never)]


def _sources(folder: str):
    for path in sorted((REPO / folder).rglob("*.py")):
        if "__pycache__" not in path.parts:
            yield path


# -- known answers: the checker finds what it must -------------------------------------------------

SYNTHETIC = '''
import numpy as np
from pdgs.errors import PdgsError

def render():
    import torch.nn
    from pdgs.trainer.prepare import pipeline
    from ..eval import metrics
    from .gpu import sort
    import importlib
    importlib.import_module("pdgs.trainer.export")

class Late:
    def method(self):
        from pdgs import trainer
'''


def test_checker_finds_every_kind_of_violation():
    found = sorted(violations(SYNTHETIC, "pdgs.player.play", NEVER["player"]), key=lambda v: int(v.split(":")[0]))
    assert found == ["6: torch.nn", "7: pdgs.trainer.prepare", "7: pdgs.trainer.prepare.pipeline",
                     "8: pdgs.eval", "8: pdgs.eval.metrics", "11: pdgs.trainer.export", "15: pdgs.trainer"], found


def test_checker_resolves_relative_imports():
    names = [n for _, n in imported_modules("from . import a\nfrom ..b import c\n", "pdgs.player.gpu.sort")]
    assert names == ["pdgs.player.gpu", "pdgs.player.gpu.a", "pdgs.player.b", "pdgs.player.b.c"]
    names = [n for _, n in imported_modules("from . import a\n", "pdgs.player.gpu", is_package=True)]
    assert names == ["pdgs.player.gpu", "pdgs.player.gpu.a"]


def test_checker_passes_clean_code_and_prefixes_are_whole_names():
    assert violations("import numpy\nfrom pdgs.errors import PdgsError\nimport torchlike\n",
                      "pdgs.player.play", NEVER["player"]) == []
    assert violations("from pdgs import evaluation_helpers\n", "pdgs.x", ("pdgs.eval",)) == []


# -- the contract on the real tree -----------------------------------------------------------------

@pytest.mark.parametrize("folder", sorted(NEVER))
def test_wing_keeps_its_nevers(folder):
    paths = list(_sources(folder))
    assert paths, f"no modules found under {folder}/"
    bad = []
    for path in paths:
        module = module_name(folder, path)
        for v in violations(path.read_text(), module, NEVER[folder], path.name == "__init__.py"):
            bad.append(f"{path.relative_to(REPO)}:{v}")
    assert not bad, f"{folder}/ imports what it must never import:\n" + "\n".join(bad)


def test_every_source_folder_is_covered():
    # a new wing must be given its nevers here
    folders = {p.parent.name for p in REPO.glob("*/__init__.py")}
    assert folders <= set(WINGS), folders - set(WINGS)
    assert set(NEVER) == set(WINGS) - {"eval"}  # eval sits on top and may import any wing
