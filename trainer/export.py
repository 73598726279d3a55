"""`pdgs-export RUN --out exported_models/NAME`: a training checkpoint -> a player bundle
(docs/bundle-format.md): the canonical Gaussians as a standard PLY, the motion generator as
ONNX, the binding, the playback tracks and the background plate, with checksums."""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from pdgs.checksum import sha256_file
from pdgs.errors import PdgsError
from pdgs.features import feature_info
from pdgs.gaussians import GaussianCloud
from pdgs.phonemes import PHONES, VOCAB_VERSION
from pdgs.ply import write_ply
from pdgs.trainer.avatar import Avatar
from pdgs.trainer.checkpoint import load_checkpoint
from pdgs.trainer.config import from_dict
from pdgs.trainer.data import resize_square
from pdgs.trainer.motion import MotionConfig, MotionGenerator
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.preview import write_png

FORMAT_VERSION = 1
OPSET = 17
RECEPTIVE_FIELD = 31  # the expression encoder's dilations 1, 2, 4, 8 with kernel 3


class _OnnxMotion(torch.nn.Module):
    """The exported graph: (audio [1,T,F], phonemes [1,T], blink [1,T]) -> (deform [1,T,V,3], gate [1,T])."""

    def __init__(self, motion: MotionGenerator):
        super().__init__()
        self.motion = motion

    def forward(self, audio, phonemes, blink):
        deform, gate = self.motion(audio, phonemes, blink)
        # The audio-only variant ignores the phonemes; the exporter would drop the unused input,
        # and every bundle must take the same three inputs.
        return deform, gate + 0.0 * phonemes.to(gate.dtype)


def load_run(ckpt_path) -> tuple[dict, Avatar, MotionGenerator]:
    state = load_checkpoint(ckpt_path)
    avatar = Avatar(**state["avatar"])
    motion = MotionGenerator(MotionConfig(**state["motion_config"]), **state["motion_args"])
    motion.load_state_dict(state["motion"])
    return state, avatar.eval(), motion.eval()


def export_onnx(motion: MotionGenerator, path: Path, frames: int = 40) -> None:
    f = motion.feature_mean.shape[0]
    args = (torch.zeros(1, frames, f), torch.zeros(1, frames, dtype=torch.int64), torch.zeros(1, frames))
    torch.onnx.export(
        _OnnxMotion(motion), args, str(path), input_names=["audio", "phonemes", "blink"],
        output_names=["deform", "gate"], opset_version=OPSET, dynamo=False,
        dynamic_axes={"audio": {1: "T"}, "phonemes": {1: "T"}, "blink": {1: "T"}, "deform": {1: "T"},
                      "gate": {1: "T"}})


def canonical_cloud(avatar: Avatar, reference_pose: torch.Tensor) -> GaussianCloud:
    with torch.no_grad():
        posed = avatar.posed(reference_pose)
    p = {k: v.detach().numpy() for k, v in posed.items()}
    return GaussianCloud(p["means"], p["log_scales"], p["quats"], p["opacity_raw"], p["sh"])


def export_bundle(ckpt_path, out_dir, name: str | None = None) -> Path:
    """Write the bundle folder; returns its path."""
    state, avatar, motion = load_run(ckpt_path)
    cfg = from_dict(state["config"])
    out_dir = Path(out_dir)
    name = name or out_dir.name
    ds = load_dataset(state["dataset"]) if Path(state["dataset"]).is_dir() else None
    if ds is None:
        raise PdgsError(f"the run's dataset {state['dataset']} is gone: the bundle needs its tracks and plate")
    res = int(state["resolution"])
    poses = np.asarray(ds.head_pose, np.float32)
    ref_frame = int(state["seed_info"]["seed_frame"])
    reference = torch.as_tensor(poses[ref_frame])
    cam = ds.camera(0).with_size(res, res)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    os.chmod(tmp, 0o755)  # mkdtemp makes it private; the bundle is an ordinary folder
    try:
        write_ply(tmp / "avatar.ply", canonical_cloud(avatar, reference))
        np.savez(tmp / "binding.npz", group=avatar.group.numpy().astype(np.uint8),
                 bind_vertices=avatar.bind_vertices.numpy().astype(np.int32),
                 bind_weights=avatar.bind_weights.numpy().astype(np.float32))
        train = ds.train_ids
        np.savez(tmp / "tracks.npz", head_pose=poses, blink=np.asarray(ds.blink, np.float32),
                 train_frames=np.array([train[0], train[-1] + 1], np.int64))
        write_png(tmp / "background.png", resize_square(ds.background(), res))
        export_onnx(motion, tmp / "motion.onnx")
        files = {p.name: {"bytes": p.stat().st_size, "sha256": sha256_file(p)} for p in sorted(tmp.iterdir())}
        manifest = {
            "format_version": FORMAT_VERSION, "kind": "pdgs-bundle", "name": name,
            "created": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "fps": 25, "camera": {k: v for k, v in cam.to_dict().items() if k in ("width", "height", "fx", "fy",
                                                                              "cx", "cy")},
            "reference_pose": poses[ref_frame].astype(np.float64).tolist(),
            "num_gaussians": len(avatar), "sh_degree": int(round(avatar.sh.shape[1] ** 0.5)) - 1,
            "num_vertices": int(motion.num_vertices),
            "motion": {
                "fusion": motion.cfg.fusion,
                "inputs": {"audio": [1, "T", int(motion.feature_mean.shape[0])], "phonemes": [1, "T"],
                           "blink": [1, "T"]},
                "outputs": {"deform": [1, "T", int(motion.num_vertices), 3], "gate": [1, "T"]},
                "receptive_field": RECEPTIVE_FIELD, "opset": OPSET},
            "features": feature_info(), "phonemes": {"vocab_version": VOCAB_VERSION, "phones": list(PHONES)},
            "training": {"preset": cfg.preset, "steps": int(state["step"]), "perceptual": state["perceptual"],
                         "fusion": cfg.motion.fusion, "resolution": res, "dataset_frames": ds.n_frames},
            "files": files,
        }
        (tmp / "bundle.json").write_text(json.dumps(manifest, indent=2) + "\n")
        if out_dir.exists():
            old = out_dir.with_name(f".{out_dir.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(out_dir, old)
            os.replace(tmp, out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out_dir


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pdgs-export", description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="a run folder of pdgs-train (or its checkpoint.pt)")
    ap.add_argument("--out", required=True, help="the bundle folder, e.g. exported_models/NAME")
    ap.add_argument("--name", help="the avatar's name (default: the folder's name)")
    args = ap.parse_args(argv)
    try:
        path = export_bundle(args.checkpoint, args.out, args.name)
    except PdgsError as exc:
        print(f"pdgs-export: error: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
