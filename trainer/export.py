"""`pdgs-export RUN --out exported_models/NAME`: a training checkpoint -> a player bundle
(docs/bundle-format.md): the canonical Gaussians as a standard PLY, the motion generator as
ONNX, the binding, the playback tracks and the background plate, with checksums."""

from __future__ import annotations

import dataclasses
import datetime
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

from pdgs.atomic import atomic_dir, remove_leftovers
from pdgs.bundle_format import build_manifest, write_manifest
from pdgs.errors import PdgsError
from pdgs.features import feature_info
from pdgs.gaussians import GaussianCloud
from pdgs.phonemes import PHONES, VOCAB_VERSION
from pdgs.pixels import resize_square
from pdgs.ply import write_ply
from pdgs.png import write_png
from pdgs.timebase import FPS
from pdgs.torso_motion import as_motion
from pdgs.trainer.avatar import Avatar
from pdgs.trainer.blink_shape import blink_shape_of
from pdgs.trainer.checkpoint import load_checkpoint
from pdgs.trainer.config import dropped_keys, from_dict
from pdgs.trainer.motion import MotionConfig, MotionGenerator
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.rest_face import (
    UPPER_FACE_GAIN,
    motion_gain_of,
    motion_mean_of,
    pause_face_of,
    rest_mask_of,
    silence_face_of,
)
from pdgs.trainer.torso import torso_track

OPSET = 17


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
    known = {f.name for f in dataclasses.fields(MotionConfig)}  # a run of before may hold settings since removed
    motion = MotionGenerator(MotionConfig(**{k: v for k, v in state["motion_config"].items() if k in known}),
                             **state["motion_args"])
    motion.load_state_dict(state["motion"])
    return state, avatar.eval(), motion.eval()


def export_onnx(motion: MotionGenerator, path: Path, frames: int = 40) -> None:
    f = motion.feature_mean.shape[0]
    args = (torch.zeros(1, frames, f), torch.zeros(1, frames, dtype=torch.int64), torch.zeros(1, frames))
    with warnings.catch_warnings():
        # The tracer's notes on constants (the blink kernel), on slices it cannot fold and on index
        # writes that could repeat an index (ours do not) say nothing a user can act on; the exported
        # graph is checked against the torch model (tests/trainer/test_export.py).
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", message="Constant folding")
        warnings.filterwarnings("ignore", message="Warning: ONNX export does not support duplicated values")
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


def static_follow(avatar: Avatar) -> np.ndarray:
    """[N] float32: how far each static Gaussian follows the head (clamped to [0, 1]; 0 elsewhere;
    with a follow field, its values where the Gaussians are)."""
    with torch.no_grad():
        return avatar.follow_weights().cpu().numpy().astype(np.float32)


def write_tracks(path: Path, ds, torso: np.ndarray | None = None, head_pose: np.ndarray | None = None,
                 upper_face_gain: float = UPPER_FACE_GAIN) -> dict:
    """tracks.npz of the dataset: the playback tracks, the rest in pauses (trainer/rest_face.py: the
    speaker's pause face from the training split, the silence face where the split has silences of
    a second or more, the mask of what rests), the motion model's gain
    per vertex about the training split's mean deformation (`upper_face_gain` on the eyes and brows,
    trainer/rest_face.py), the blink shape
    (trainer/blink_shape.py) and the torso's motion torso [T, 3, 4] (trainer/torso.py; None: not
    written, the player holds the torso still). head_pose [T, 4, 4]: the run's refined poses
    (trainer/head_track.py; None: the dataset's) -> {"pause_frames": n, "silence_frames": n (0: no
    silence face), "lid_closing_mm": of a full blink}."""
    train = ds.train_ids
    face, info = pause_face_of(ds.residuals, ds.audio(), train)
    silence, silence_info = silence_face_of(ds.residuals, ds.phone_intervals, ds.fps, train)
    blink, blink_info = blink_shape_of(ds.residuals, ds.blink, train, ds.neutral)
    extra = {} if torso is None else {"torso_motion": as_motion(torso).astype(np.float32)}
    if silence is not None:
        extra["silence_face"] = silence
    head_pose = ds.head_pose if head_pose is None else head_pose
    mask = rest_mask_of(ds.neutral)
    np.savez(path, head_pose=np.asarray(head_pose, np.float32), blink=np.asarray(ds.blink, np.float32),
             train_frames=np.array([train[0], train[-1] + 1], np.int64), rest_face=face,
             rest_mask=mask, motion_gain=motion_gain_of(mask, upper_face_gain),
             motion_mean=motion_mean_of(ds.residuals, train), blink_shape=blink,
             blink_mean=np.float32(blink_info["blink_mean"]), **extra)
    return {"pause_frames": info["frames"], "silence_frames": silence_info["frames"],
            "lid_closing_mm": blink_info["lid_closing_mm"]}


def _torso_of(state: dict, cfg, ds, ref_frame: int) -> np.ndarray | None:
    """The torso's motion [T, 3, 4] the run trained with: its checkpoint's (measured again for a
    checkpoint written before runs kept it); None for a run without it."""
    if "torso" in state:
        return np.asarray(state["torso"], np.float32) if cfg.torso_track else None
    return torso_track(ds, ref_frame) if cfg.torso_track else None


def provenance_of(state: dict, made_by: dict | None) -> tuple[dict, list[str]]:
    """(bundle.json's `provenance`, what the run lacks, a line each): the run's command, commit,
    seconds and dataset as its checkpoint recorded them, and the export's own command. A run of an
    older version is exported all the same; the lines say what its bundle cannot tell."""
    run = state.get("provenance")
    lacks = []
    if run is None:
        lacks.append("the run recorded no provenance (trained before runs did): the bundle cannot say which "
                     "command, commit or dataset made it")
        run = {}
    else:
        if not (run.get("dataset") or {}).get("made_by"):
            lacks.append("the run's dataset recorded no pdgs-prepare command (prepared before datasets did)")
        if str((run.get("run") or {}).get("commit", "")).endswith("-dirty"):
            lacks.append("the run was trained from uncommitted code (its commit ends in -dirty)")
    dropped = dropped_keys(state["config"])
    if dropped:
        lacks.append(f"the run's settings {', '.join(dropped)} no longer exist and are ignored")
    return {**run, "export": made_by}, lacks


def export_bundle(ckpt_path, out_dir, name: str | None = None, upper_face_gain: float = UPPER_FACE_GAIN,
                  made_by: dict | None = None) -> Path:
    """Write the bundle folder; returns its path. upper_face_gain: the share of the motion model's
    eye, brow and forehead deformation the player shows (trainer/rest_face.py motion_gain_of).
    made_by: the export command's provenance (pdgs.provenance.record)."""
    state, avatar, motion = load_run(ckpt_path)
    cfg = from_dict(state["config"], lenient=True)
    provenance, lacks = provenance_of(state, made_by)
    for line in lacks:
        print(f"pdgs-export: note: {line}", file=sys.stderr)
    out_dir = Path(out_dir)
    name = name or out_dir.name
    ds = load_dataset(state["dataset"]) if Path(state["dataset"]).is_dir() else None
    if ds is None:
        raise PdgsError(f"the run's dataset {state['dataset']} is gone: the bundle needs its tracks and plate")
    res = int(state["resolution"])
    poses = np.asarray(state.get("head_pose", ds.head_pose), np.float32)  # as the run refined them
    ref_frame = int(state["seed_info"]["seed_frame"])
    # the pose the avatar's static group and head motion are defined against: the seeding frame's as
    # tracked (its refined pose may differ; the player takes this one from the manifest)
    reference = avatar.reference_pose.float()
    cam = ds.camera(0).with_size(res, res)
    remove_leftovers(out_dir.parent, [out_dir.name])  # the temporary folder of an export killed before
    with atomic_dir(out_dir) as tmp:  # renamed into place whole, with ordinary permissions
        write_ply(tmp / "avatar.ply", canonical_cloud(avatar, reference))
        np.savez(tmp / "binding.npz", group=avatar.group.numpy().astype(np.uint8),
                 bind_vertices=avatar.bind_vertices.numpy().astype(np.int32),
                 bind_weights=avatar.bind_weights.numpy().astype(np.float32),
                 follow=static_follow(avatar))
        write_tracks(tmp / "tracks.npz", ds, _torso_of(state, cfg, ds, ref_frame), poses, upper_face_gain)
        write_png(tmp / "background.png", resize_square(ds.background(), res))
        export_onnx(motion, tmp / "motion.onnx")
        manifest = build_manifest(
            tmp, name=name, created=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            fps=FPS, camera={k: v for k, v in cam.to_dict().items()
                             if k in ("width", "height", "fx", "fy", "cx", "cy")},
            reference_pose=reference.numpy().astype(np.float64).tolist(),
            num_gaussians=len(avatar), sh_degree=int(round(avatar.sh.shape[1] ** 0.5)) - 1,
            num_vertices=int(motion.num_vertices),
            motion={
                "fusion": motion.cfg.fusion,
                "inputs": {"audio": [1, "T", int(motion.feature_mean.shape[0])], "phonemes": [1, "T"],
                           "blink": [1, "T"]},
                "outputs": {"deform": [1, "T", int(motion.num_vertices), 3], "gate": [1, "T"]},
                "receptive_field": int(motion.receptive_field), "lookahead": int(motion.lookahead),
                "phoneme_lookahead": int(motion.phoneme_lookahead), "history": int(motion.history),
                "opset": OPSET},
            features=feature_info(), phonemes={"vocab_version": VOCAB_VERSION, "phones": list(PHONES)},
            training={"preset": cfg.preset, "steps": int(state["step"]), "perceptual": state["perceptual"],
                      "fusion": cfg.motion.fusion, "resolution": res, "dataset_frames": ds.n_frames,
                      "seed": cfg.seed, "config": state["config"]},
            provenance=provenance)
        write_manifest(tmp, manifest)  # last: a folder with a manifest is a finished bundle
    return out_dir
