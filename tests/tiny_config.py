"""The tiny training configuration the tests share: a few steps at 64 px, few Gaussians, a small
motion generator."""

from __future__ import annotations

import dataclasses

from pdgs.trainer.config import PRESETS, SeedConfig, with_overrides
from pdgs.trainer.densify import DensifyConfig
from pdgs.trainer.motion import MotionConfig


def tiny(canonical=6, joint=6, fusion="gated", **kw):
    cfg = with_overrides(PRESETS["quick"], resolution=64, canonical_steps=canonical, joint_steps=joint,
                         compile=False, preview_every=1000, checkpoint_every=1000, log_every=1, **kw)
    return dataclasses.replace(
        cfg, seeding=SeedConfig(face_per_triangle=1, mouth_points=40, rigid_points=300, static_points=150),
        densify=DensifyConfig(start=3, stop=10, interval=3, budget=1500, opacity_reset_interval=0),
        motion=MotionConfig(hidden=32, expression_hidden=16, fusion=fusion, closure_blend=1.0))
