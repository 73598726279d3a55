"""Checkpoints: everything a run needs to resume exactly (parameters, optimizer and densifier
state, random generators), written atomically. Format documented in docs/training.md."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from pdgs.atomic import atomic_path
from pdgs.errors import PdgsError

KIND = "pdgs-checkpoint"
VERSION = 1
FILENAME = "checkpoint.pt"


def checkpoint_path(path: str | os.PathLike) -> Path:
    """A run folder or a checkpoint file -> the checkpoint file."""
    path = Path(path)
    return path / FILENAME if path.is_dir() or not path.suffix else path


def save_checkpoint(path: str | os.PathLike, state: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save({"kind": KIND, "version": VERSION, **state}, tmp)


def load_checkpoint(path: str | os.PathLike, map_location="cpu") -> dict:
    path = checkpoint_path(path)
    if not path.is_file():
        raise PdgsError(f"{path}: no checkpoint there")
    try:
        state = torch.load(path, map_location=map_location, weights_only=False)
    except (OSError, RuntimeError, EOFError) as exc:
        raise PdgsError(f"{path}: unreadable checkpoint ({exc})") from None
    if not isinstance(state, dict) or state.get("kind") != KIND:
        raise PdgsError(f"{path}: not a PD-GS checkpoint")
    if state.get("version") != VERSION:
        raise PdgsError(f"{path}: checkpoint version {state.get('version')}, this code reads {VERSION}")
    return state
