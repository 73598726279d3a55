"""Give a trained run the closure pose of the current rule (trainer/visemes.py `closure_pose_of`),
in a new run folder, without training again: the closure blend (motion.closure_blend) puts that pose
on the lip/jaw vertices of /p b m/ frames inside the motion generator, so a run trained before the
rule changed can be brought to it (then `pdgs-export NEW_RUN --out BUNDLE`).

    .venv/bin/python -P scripts/refresh_closure_pose.py RUN --out NEW_RUN

The pose is computed from the run's own dataset (the checkpoint's `dataset`) and training split;
everything else in checkpoint.pt (Gaussians, motion weights, optimiser states) and the run's other
files are copied unchanged. Prints the old and new pose's gap. A run without the blend is refused."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np
import torch

from pdgs.atomic import atomic_dir
from pdgs.errors import PdgsError, exit_code_of
from pdgs.phonemes import BILABIALS, phone_to_id
from pdgs.trainer.checkpoint import FILENAME, load_checkpoint, save_checkpoint
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.visemes import closure_pose_of, seen_gaps


def refresh(run: Path, out: Path) -> dict:
    """Write out/ (a copy of run/ with the new closure pose) -> {"old_gap", "new_gap", "frames"}: the
    poses' gaps seen through the cameras of the training /p b m/ frames (median), and how many made it."""
    ckpt = load_checkpoint(run / FILENAME)
    if "closure_pose" not in ckpt["motion"]:
        raise PdgsError(f"{run}: trained without the closure blend (motion.closure_blend 0): no pose to refresh")
    if out.exists():
        raise PdgsError(f"{out} exists: --out must be a new folder")
    ds = load_dataset(ckpt["dataset"])
    bilabial = [phone_to_id(p) for p in BILABIALS]
    pose, info = closure_pose_of(ds.neutral, ds.residuals, ds.phone_tokens, ds.train_ids, ds.articulation_ids,
                                 bilabial, project=ds.project)
    old = ckpt["motion"]["closure_pose"].cpu().numpy()
    new = torch.as_tensor(pose)
    ckpt["motion"]["closure_pose"] = new
    if "closure_pose" in ckpt.get("motion_args", {}):
        ckpt["motion_args"]["closure_pose"] = new.clone()
    tokens, frames = np.asarray(ds.phone_tokens), np.asarray(ds.train_ids)
    sel = frames[np.isin(tokens[frames], bilabial)]
    ids = np.asarray(ds.articulation_ids)

    def seen(p):
        meshes = np.repeat(np.asarray(ds.neutral, np.float64)[None], len(sel), 0)
        meshes[:, ids] += p
        return float(np.median(seen_gaps(meshes, sel, ds.project)))

    with atomic_dir(out) as part:  # a killed copy leaves no run-looking folder
        shutil.copytree(run, part, ignore=shutil.ignore_patterns(FILENAME), dirs_exist_ok=True)
        save_checkpoint(part / FILENAME, ckpt)
    return {"old_gap": seen(old), "new_gap": seen(pose), "frames": info["frames"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="refresh_closure_pose", description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a pdgs-train run folder")
    ap.add_argument("--out", type=Path, required=True, help="the new run folder")
    args = ap.parse_args(argv)

    def go() -> int:
        r = refresh(args.run, args.out)
        print(f"closure pose from {r['frames']} frames: gap {r['old_gap']:.4f} -> {r['new_gap']:.4f} -> {args.out}")
        return 0

    return exit_code_of("refresh_closure_pose", go)


if __name__ == "__main__":
    sys.exit(main())
