"""The tiny training configuration the tests share: a few steps at 64 px, few Gaussians, a small
motion generator."""

from __future__ import annotations

import dataclasses

from pdgs.trainer.config import PRESETS, SeedConfig, with_overrides
from pdgs.trainer.densify import DensifyConfig
from pdgs.trainer.motion import MotionConfig


def tiny(canonical=6, joint=6, fusion="gated", **kw):
    kw.setdefault("head_refine", False)  # a pass renders every frame: the tests that want one ask for it
    cfg = with_overrides(PRESETS["quick"], resolution=64, canonical_steps=canonical, joint_steps=joint,
                         compile=False, preview_every=1000, checkpoint_every=1000, log_every=1, **kw)
    return dataclasses.replace(
        cfg, seeding=SeedConfig(face_per_triangle=1, mouth_points=40, rigid_points=300, static_points=150),
        densify=DensifyConfig(start=3, stop=10, interval=3, budget=1500, opacity_reset_interval=0),
        motion=MotionConfig(hidden=32, expression_hidden=16, fusion=fusion, closure_blend=1.0, expression_augment=1.0))


def nudged_bundle(dataset, root, cfg):
    """Train `cfg` on `dataset` into root/run, nudge the motion generator off its zero start (so that
    the deformation is visible to comparisons), save, and export root/bundle: -> (run, bundle)."""
    import torch

    from pdgs.trainer.export import export_bundle
    from pdgs.trainer.train import Trainer

    trainer = Trainer(dataset, root / "run", cfg, progress=False)
    trainer.run()
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in trainer.motion.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=gen))
    trainer.save()
    return root / "run", export_bundle(root / "run", root / "bundle")
