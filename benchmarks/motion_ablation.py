"""The motion generator alone, trained on a dataset's tracked mesh motion and measured on the mesh:
a cheap ablation of the articulation losses and model options (minutes per variant, no Gaussians).

    .venv/bin/python -P benchmarks/motion_ablation.py DATASET --speech F [--speech F ...] \
        [--variant NAME=key=value,key=value ...] [--seeds 0 1] [--steps N] [--out results.json]

Each variant trains a fresh motion generator for the quick preset's Stage 2 steps (or --steps) with
the Stage 2 motion terms only (landmark, mesh, lip gap, phoneme branch, each frame weighted by its
closure weight; trainer.train.Trainer.motion_losses), none of the image loss (which in a real run
also reaches the motion generator through the render). Then the mesh it predicts - neutral + D_total,
projected with the frame's camera - is measured like pdgs-eval measures a rendered frame
(eval.metrics.closure on the mediapipe-numbered mesh points): the closure rate of /p b m/, the
median segment minimum, the rest gap, the open-vowel gap and the lip jitter, and the upper face's
motion (eval.metrics.upper_face: mm of the eye and brow points, median over frames),
  tracked   the dataset's tracked mesh on the training frames (the target: what the model can reach)
  train     the model on its own training speech (the same frames)
  test      the model on the held-out test split's speech (its own blinks), against the tracked
            mesh there: besides the lip measures, `lower_mm` / `upper_mm`, the mean vertex distance
            to the tracked mesh at and below the subnasale / above it (trainer/rest_face.py's mask):
            how near the audio-driven face comes to the real one on speech it did not learn from
  new       the model on each --speech (its transcript beside it, a still pose), pooled over files
  new_adapted  the same with the features' speech mean matched to the training speech's
            (pdgs.features.adapt; an experiment: pdgs-play does not do it)
  new NAME  with --per-file: each --speech on its own
  new_lip_stream  with --streams: `new` with D_exp's share at and below the subnasale taken out
            (trainer/rest_face.py's mask; the closure blend as it was): what the articulation stream
            alone gives the lips where the expression stream reaches them too
            (motion.expression_on_lips); with --per-file also per file ("lip_stream NAME")
and the LFM gate (gated fusion; 0 elsewhere) on the training speech and pooled over new speech: its
mean and spread over frames and its mean per phone class (`gate_by_class`).
A variant is NAME=key=value,...: dotted TrainConfig keys (loss.lip_gap_weight=0, motion.fusion=none).
"base" (the preset as it is) runs first (unless --no-base), after any --checkpoint (a trained run, measured the
same way: the joint training's motion generator against the motion-only one). Times on a shared CPU are inflated.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROWS = ("tracked", "train", "test", "new", "new_adapted")
KEYS = ("closure_rate", "median_segment_min", "rest_gap", "open_vowel_gap", "lip_jitter", "upper_face_motion",
        "lower_mm", "upper_mm")


def parse_variant(text: str) -> tuple[str, dict]:
    """'NAME=key=value,key=value' -> (NAME, {key: value}), each item as pdgs-train --set reads it."""
    from pdgs.trainer.config import parse_setting

    name, _, rest = text.partition("=")
    try:
        return name, dict(parse_setting(item) for item in filter(None, rest.split(",")))
    except ValueError as exc:
        raise SystemExit(f"motion_ablation: --variant {text!r}: {exc}") from None


def mesh_track(ds, deform: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(gap [T], width [T]) of the mesh neutral + deform [T, V, 3] seen at poses [T, 4, 4]."""
    from pdgs.eval.metrics import closure

    v = np.asarray(ds.neutral, np.float64)[None] + deform
    cam = np.einsum("tij,tvj->tvi", poses[:, :3, :3], v) + poses[:, None, :3, 3]
    pts = np.stack([ds.fx * cam[..., 0] / cam[..., 2] + ds.cx, ds.fy * cam[..., 1] / cam[..., 2] + ds.cy], -1)
    return closure.lip_measures(pts)


def _pooled(stats: list[dict]) -> dict:
    """Segment-weighted closure rate, plain medians of the others (over the files that have them)."""
    out = {}
    n = sum(s["n_segments"] for s in stats if isinstance(s["closure_rate"], float))
    out["closure_rate"] = (sum(s["closure_rate"] * s["n_segments"] for s in stats
                               if isinstance(s["closure_rate"], float)) / n) if n else None
    for k in KEYS[1:]:
        vals = [s[k] for s in stats if isinstance(s.get(k), float)]
        out[k] = statistics.median(vals) if vals else None
    out["n_segments"] = n
    return out


def _floats(stats: dict) -> dict:
    return {k: (float(v) if isinstance(v, (float, int)) and not isinstance(v, bool) else None)
            for k, v in stats.items() if k in (*KEYS, "n_segments")}


def _segment(tr, ds, d, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray, list, np.ndarray]:
    """The model on frames [lo, hi) of the dataset (their features, phonemes and blinks) ->
    (deform [T, V, 3], the frames' head poses [T, 4, 4], the phone intervals in the segment's time,
    the mean LFM gate [T])."""
    import torch

    from pdgs.timebase import FPS

    with torch.no_grad():
        deform, gate = tr.motion(d.audio[None, lo:hi], d.phonemes[None, lo:hi], d.blink[None, lo:hi])
    ivs = [(a - lo / FPS, b - lo / FPS, lab) for a, b, lab in ds.phone_intervals if b > lo / FPS and a < hi / FPS]
    return deform[0].numpy(), np.asarray(ds.head_pose, np.float64)[lo:hi], ivs, gate[0].numpy()


def _measured(ds, deform: np.ndarray, poses: np.ndarray, ivs: list) -> dict:
    """A row's lip measures (eval.metrics.closure) and upper-face motion of the mesh neutral + deform."""
    from pdgs.eval.metrics import closure
    from pdgs.eval.metrics.upper_face import upper_face_motion
    from pdgs.timebase import FPS

    gap, width = mesh_track(ds, deform, poses)
    return {**closure.closure_stats(gap, ivs, FPS, width), "upper_face_motion": upper_face_motion(deform)}


def _held_out(tr, ds, d) -> dict:
    """The "test" row: the model on the test split, measured like the other rows, plus its mean
    vertex distance (mm) to the tracked mesh below / above the subnasale."""
    from pdgs.trainer.rest_face import rest_mask_of

    lo, hi = int(d.test_ids[0]), int(d.test_ids[-1]) + 1
    deform, poses, ivs, _ = _segment(tr, ds, d, lo, hi)
    err = np.linalg.norm(deform - np.asarray(ds.residuals, np.float64)[lo:hi], axis=-1).mean(0) * 1000.0  # [V] mm
    lower = rest_mask_of(ds.neutral) > 0.5
    return {**_measured(ds, deform, poses, ivs),
            "lower_mm": float(err[lower].mean()), "upper_mm": float(err[~lower].mean())}


def run_variant(dataset: Path, changes: dict, seed: int, steps: int | None, speech: list, work: Path,
                checkpoint: Path | None = None, per_file: bool = False, streams: bool = False) -> dict:
    """speech: [(name, features, intervals, tokens)]."""
    import torch

    from pdgs.trainer.config import PRESETS, with_overrides
    from pdgs.trainer.rest_face import rest_mask_of
    from pdgs.trainer.train import Trainer

    cfg = with_overrides(PRESETS["quick"], seed=seed, compile=False, **changes)
    if steps is not None:
        cfg = with_overrides(cfg, joint_steps=steps)
    tr = Trainer(dataset, work, cfg, device="cpu", progress=False)
    d, ds = tr.data, tr.ds
    tr.step = cfg.canonical_steps
    start = time.perf_counter()
    if checkpoint is not None:  # measure a trained run's motion generator instead
        from pdgs.trainer.checkpoint import load_checkpoint
        from pdgs.trainer.motion import MotionConfig, MotionGenerator

        state = load_checkpoint(checkpoint)
        tr.motion = MotionGenerator(MotionConfig(**state["motion_config"]), **state["motion_args"])
        tr.motion.load_state_dict(state["motion"])
    last: list[dict] = []
    for _ in range(0 if checkpoint is not None else cfg.joint_steps):
        batch = tr.rng.choice(d.train_ids, cfg.loss.motion_batch)
        _, loss, terms = tr.motion_losses(batch)
        last.append(terms)
        tr.mopt.zero_grad(set_to_none=True)
        loss.backward()
        tr.mopt.step()
        tr.step += 1
    seconds = time.perf_counter() - start
    tr.motion.eval()
    lo, hi = int(d.train_ids[0]), int(d.train_ids[-1]) + 1
    deform, poses, ivs, gate = _segment(tr, ds, d, lo, hi)
    rows = {row: _measured(ds, dfm, poses, ivs)
            for row, dfm in (("tracked", np.asarray(ds.residuals)[lo:hi]), ("train", deform))}
    from pdgs.features.adapt import match_speech_mean, speech_mean

    reference = speech_mean(np.asarray(ds.features)[lo:hi])
    pose = poses[0]
    rows["test"] = _held_out(tr, ds, d)
    rows = {k: _floats(v) for k, v in rows.items()}
    new_gates = []  # the gate on each new speech as it is
    lower = torch.as_tensor(rest_mask_of(ds.neutral), dtype=torch.float32)[None, None, :, None]
    lip_stream = []  # --streams: D_exp's lower-face share taken out
    for row, ref in (("new", None), ("new_adapted", reference)):
        new = []
        for name, features, intervals, tokens in speech:
            t = len(features)
            a = torch.as_tensor(match_speech_mean(features, ref).reshape(t, -1))[None]
            inputs = (a, torch.as_tensor(tokens)[None], torch.zeros(1, t))
            with torch.no_grad():
                dn, gn = tr.motion(*inputs)
                d_exp = tr.motion.streams(*inputs)["d_exp"] if streams and ref is None else None
            still = np.repeat(pose[None], t, 0)
            if ref is None:
                new_gates.append(gn[0].numpy())
            new.append(_measured(ds, dn[0].numpy(), still, intervals))
            if per_file and ref is None:
                rows[f"new {name}"] = _floats(new[-1])
            if d_exp is not None:
                lip_stream.append(_measured(ds, (dn - d_exp * lower)[0].numpy(), still, intervals))
                if per_file:
                    rows[f"lip_stream {name}"] = _floats(lip_stream[-1])
        rows[row] = _pooled(new) if new else None
    if lip_stream:
        rows["new_lip_stream"] = _pooled(lip_stream)
    final = {k: round(statistics.mean(t[k] for t in last[-50:]), 4) for k in last[-1]} if last else {}
    from pdgs.eval.metrics.gate_classes import gate_by_class

    gates = {"train": gate_by_class(gate, d.phonemes[lo:hi].cpu().numpy())}
    if speech:
        gates["new"] = gate_by_class(np.concatenate(new_gates), np.concatenate([tok for *_, tok in speech]))
    return {"rows": rows, "train_seconds": round(seconds, 1), "final_terms": final, "gate": gates}


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--speech", type=Path, action="append", default=[], help="new speech (a .txt beside it)")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=key=value,...")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--steps", type=int, help="motion steps (default: the quick preset's joint_steps)")
    ap.add_argument("--out", type=Path, help="write the results as JSON here")
    ap.add_argument("--no-base", action="store_true", help="leave out the base variant")
    ap.add_argument("--per-file", action="store_true", help="also a row per --speech (the new row pools them)")
    ap.add_argument("--streams", action="store_true",
                    help="also new speech with the expression stream's lower-face share taken out")
    ap.add_argument("--checkpoint", type=Path, action="append", default=[],
                    help="also measure this trained run's motion generator (a checkpoint.pt; repeatable)")
    args = ap.parse_args(argv)

    import tempfile

    from pdgs.eval.ladder import speech_inputs

    speech = []
    for s in args.speech:
        tr = s.with_suffix(".txt")
        features, intervals, tokens, _ = speech_inputs(s, tr if tr.is_file() else None)
        speech.append((s.stem, features, intervals, tokens))
    variants = [(str(c), {}, c) for c in args.checkpoint]
    named = [("base", {})] * (not args.no_base) + [parse_variant(v) for v in args.variant]
    variants += [(n, ch, None) for n, ch in named]
    results = {}
    for name, changes, ckpt in variants:
        for seed in args.seeds[:1] if ckpt else args.seeds:
            with tempfile.TemporaryDirectory() as work:
                r = run_variant(args.dataset, changes, seed, args.steps, speech, Path(work), ckpt, args.per_file,
                                args.streams)
            results.setdefault(name, {"changes": changes, "seeds": {}})["seeds"][seed] = r
            rows = r["rows"]
            cells = "  ".join(f"{row}: " + " ".join(_fmt((rows[row] or {}).get(k)) for k in KEYS)
                              for row in (*ROWS, *(r for r in rows if r not in ROWS)))
            print(f"{name:>18} seed {seed}  {cells}  ({r['train_seconds']} s) {r['final_terms']}", flush=True)
            print(f"{'':>18} gate  " + "  ".join(f"{row}: " + " ".join(f"{k} {_fmt(v)}" for k, v in g.items())
                                                for row, g in r["gate"].items()), flush=True)
            if args.out:
                args.out.write_text(json.dumps(results, indent=1))
    print("columns per row: " + ", ".join(KEYS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
