"""`pdgs-eval RUN_OR_BUNDLE DATASET --out REPORT`: the paper's measurements on the dataset's test
split, rendered with that split's real head poses and blinks and driven by its audio (the field's
protocol, docs/metrics.md), plus a no-motion baseline (the canonical avatar alone) for the mouth.
`--compare A B C` puts several avatars of one dataset in one table (the fusion ablation);
`--compare gated=A0,A1 concat=B0,B1` adds each variant's mean and seed spread (eval/ablation.py). The closure
ladder (eval/ladder.py) follows lip closures from the real frames through tracking, rendering and the
motion model to new speech (`--speech`). `pdgs-eval --grid BUNDLE... --speech F` makes the phoneme x
avatar grid instead (eval/grid.py)."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pdgs.errors import PdgsError, exit_code_of
from pdgs.eval import ablation
from pdgs.eval.ladder import SHEETS, LadderRow, closure_ladder, ladder_summary, mouth_sheets, speech_pairs
from pdgs.eval.metrics import articulation, closure, image, landmarks, lmd_track, psnr_track, quality, regions
from pdgs.eval.metrics.gate_plot import plot_gate
from pdgs.eval.metrics.report import read_metrics, side_by_side_writer, write_report
from pdgs.eval.metrics.result import NotComputed
from pdgs.eval.metrics.upper_face import UPPER_FACE_IDS
from pdgs.eval.tracks import model_on_clip, real_poses, with_tracked_part
from pdgs.pixels import resize_square, to_rgb8
from pdgs.png import write_png
from pdgs.timebase import FPS, SAMPLES_PER_FRAME
from pdgs.trainer.prepare.dataset import load_dataset


@dataclass
class Rendered:
    """A test split rendered: frames [T, R, R, 3] uint8 with motion and without (static), the mean
    gate per frame [T], the render resolution, the deformation shown [T, V, 3], the frames
    rendered with the dataset's tracked deformation instead [T, R, R, 3] (None when the dataset's
    mesh is not the bundle's), and `half_tracked`: {"upper" | "lower": the frames of the model's
    deformation with that half of the face tracked (eval.tracks.with_tracked_part)} (empty then)."""

    frames: np.ndarray
    static: np.ndarray
    gate: np.ndarray
    resolution: int
    render_seconds: float
    fusion: str = "gated"
    deform: np.ndarray | None = None
    tracked: np.ndarray | None = None
    half_tracked: dict = field(default_factory=dict)


def render_bundle(bundle_path: Path, ds, ids: np.ndarray) -> Rendered:
    """Frames of `ids` (one contiguous segment) through the player (torch-free): the motion model on
    the segment's features, phonemes and blinks with the clip's around it as context
    (eval.tracks.model_on_clip), the segment's real head poses and torso motion."""
    from pdgs.player.bundle import load_bundle
    from pdgs.player.motion import MotionModel
    from pdgs.player.play import BundlePlayer

    bundle = load_bundle(bundle_path)
    player = BundlePlayer(bundle)
    deform, gate = model_on_clip(MotionModel.of(bundle), ds, int(ids[0]), int(ids[-1]) + 1)
    poses = real_poses(bundle, ds)[ids]
    torso = bundle.torso_motion[ids]  # the real frames' torso, as their real head poses
    player.frame(deform[0], poses[0], torso[0])  # compiles the pipelines: not part of the frame rate

    def render(d):  # d [T, V, 3], or [None] * T for no motion -> [T, R, R, 3] uint8
        return np.stack([to_rgb8(player.frame(x, p, s)) for x, p, s in zip(d, poses, torso, strict=True)])

    start = time.perf_counter()
    frames = render(deform)
    seconds = time.perf_counter() - start
    static = render([None] * len(ids))
    residuals = np.asarray(ds.residuals, np.float32)[ids]
    tracked, half = None, {}
    if residuals.shape[1] == bundle.num_vertices:
        tracked = render(residuals)
        half = {part: render(with_tracked_part(deform, residuals, bundle.rest_mask, part))
                for part in ("upper", "lower")}
    return Rendered(frames, static, gate, bundle.camera.width, seconds,
                    bundle.manifest["motion"]["fusion"], deform, tracked, half)


def _mean(values) -> float | NotComputed:
    """Mean of per-frame scores; the first frame's NotComputed when none could be scored."""
    scored = [v for v in values if not isinstance(v, NotComputed)]
    if scored:
        return float(np.mean(scored))
    return next((v for v in values if isinstance(v, NotComputed)), NotComputed("no frame"))


def measure(ds, ids: np.ndarray, rendered: Rendered, out_dir: Path, lpips_weights=None, niqe_params=None,
            video: bool = True) -> dict:
    """All metrics of one avatar on the test frames `ids`; writes the video and the gate plot."""
    res = rendered.resolution
    real = np.stack([resize_square(ds.frame(t), res) for t in ids])
    scale = res / ds.size
    lm = np.asarray(ds.landmarks)[ids, :468, :2] * scale + (scale - 1) / 2
    box = image.face_crop_box(lm, (res, res))
    m: dict = {"frames": len(ids), "resolution": res}
    masks = []
    for i, t in enumerate(ids):
        person, face = (resize_square(ds.mask(k, t), res) for k in ("person", "face"))
        masks.append(regions.region_masks(person, face, np.asarray(ds.lip_landmarks[t]) * scale + (scale - 1) / 2,
                                          lm[i, UPPER_FACE_IDS]))
    blink = np.asarray(ds.blink)[ids]
    face_db = psnr_track.face_psnr_frames(rendered.frames, real, box)
    m.update(_image_scores(rendered.frames, real, box, face_db, masks, blink))
    # The same frames with the tracked deformation: how much of the error the Gaussians make, and
    # how much the motion model's prediction adds (docs/metrics.md).
    tracked_face_db = (None if rendered.tracked is None
                       else psnr_track.face_psnr_frames(rendered.tracked, real, box))
    no_tracked = NotComputed("the dataset's mesh is not the bundle's")
    tracked = (dict.fromkeys(TRACKED_SCORES, no_tracked)
               if tracked_face_db is None
               else _image_scores(rendered.tracked, real, box, tracked_face_db, masks, blink))
    m.update({f"tracked_{k}": tracked[k] for k in TRACKED_SCORES})
    # The model's motion with one half of the face tracked: which half holds the motion's cost.
    for part in ("upper", "lower"):
        frames = rendered.half_tracked.get(part)
        m[f"psnr_face_tracked_{part}"] = (no_tracked if frames is None
                                          else float(np.mean(psnr_track.face_psnr_frames(frames, real, box))))
    with landmarks.MediapipeLips() as t1, landmarks.MediapipeLips() as t2, landmarks.MediapipeLips() as t3:
        real_lips, ren_lips, sta_lips = t1.track(real), t2.track(rendered.frames), t3.track(rendered.static)
    per_frame = {"mediapipe lips": landmarks.lmd_frames(ren_lips.points, real_lips.points)}
    m["lmd_mediapipe"] = landmarks.mean_lmd(per_frame["mediapipe lips"])
    m["tracked_lmd_mediapipe"] = no_tracked
    if rendered.tracked is not None:  # the LMD the Gaussians leave with the real motion: the rest is the model's
        with landmarks.MediapipeLips() as t4:
            m["tracked_lmd_mediapipe"] = landmarks.lmd(t4.track(rendered.tracked).points, real_lips.points)
    tokens = np.asarray(ds.phone_tokens)[ids]
    real_open = articulation.mouth_opening(real_lips.points)
    for name, track in (("", ren_lips), ("static_", sta_lips)):
        opening = articulation.mouth_opening(track.points)
        m[f"{name}closure_error"] = articulation.closure_error(opening, real_open, tokens)
        m[f"{name}opening_corr"] = articulation.opening_correlation(opening, real_open)
        m[f"{name}opening_mae"] = float(np.nanmean(np.abs(opening - real_open)))
    m["static_lmd_mediapipe"] = landmarks.lmd(sta_lips.points, real_lips.points)
    if landmarks.dlib_unavailable() is None:
        with landmarks.DlibMouth() as d1, landmarks.DlibMouth() as d2:
            dlib_pred, dlib_real = d2.track(rendered.frames).points, d1.track(real).points
        per_frame = {"dlib 48-67": landmarks.lmd_frames(dlib_pred, dlib_real), **per_frame}
        m["lmd_dlib"] = landmarks.mean_lmd(per_frame["dlib 48-67"])
        m["tracked_lmd_dlib"] = no_tracked
        if rendered.tracked is not None:
            with landmarks.DlibMouth() as d3:
                m["tracked_lmd_dlib"] = landmarks.lmd(d3.track(rendered.tracked).points, dlib_real)
    else:
        m["lmd_dlib"] = m["tracked_lmd_dlib"] = landmarks.dlib_unavailable()
    step = max(1, len(ids) // 10)  # BRISQUE and NIQE on 10 frames: they are slow and stable
    m["brisque"] = _mean([quality.brisque(f) for f in rendered.frames[::step]])
    m["brisque_real"] = _mean([quality.brisque(f) for f in real[::step]])
    m["niqe"] = _mean([quality.niqe(f, niqe_params) for f in rendered.frames[::step]])
    m["niqe_real"] = _mean([quality.niqe(f, niqe_params) for f in real[::step]])
    m["lpips"] = _lpips(rendered.frames, real, lpips_weights)
    m["sync_conf"] = quality.syncnet_not_computed()
    m["player_fps"] = len(ids) / rendered.render_seconds
    m["gate_mean"] = m["gate_std"] = NotComputed(f"the {rendered.fusion} fusion has no gate")
    fps = float(FPS)
    start = ids[0] / fps
    intervals = closure.window_intervals(ds.phone_intervals, start, start + len(ids) / fps)
    lmd_track.write_lmd_track(out_dir, ids, per_frame, intervals, fps)
    psnr_track.write_psnr_track(out_dir, ids, face_db, tracked_face_db, intervals, fps)
    if rendered.fusion == "gated":  # the concat and audio-only variants have no gate to plot
        m["gate_mean"], m["gate_std"] = float(np.mean(rendered.gate)), float(np.std(rendered.gate))
        plot_gate((np.arange(len(ids)) + 0.5) / fps, rendered.gate, intervals, out_dir / "gate.png",
                  title="Mean LFM gate activation on the test split")
    if video:
        audio = ds.audio()[int(ids[0]) * SAMPLES_PER_FRAME:(int(ids[-1]) + 1) * SAMPLES_PER_FRAME]
        with tempfile.TemporaryDirectory() as tmp:
            from pdgs.features import write_wav16

            wav = Path(tmp) / "test.wav"
            write_wav16(wav, audio)
            with side_by_side_writer(out_dir / "side_by_side.mp4", fps, wav) as w:
                for a, b in zip(real, rendered.frames, strict=True):
                    w.write(a, b)
    return m


TRACKED_SCORES = ("psnr_full", "psnr_face", "psnr_mouth", "psnr_eyes", "psnr_eyes_closed", "ssim_full",
                  *(f"error_share_{name}" for name in regions.REGIONS))


def _image_scores(frames, real, box, face_db, masks, blink) -> dict:
    """PSNR and SSIM of frames against real ([T, R, R, 3] uint8): the full frame, the face crop
    `box` (its PSNR the mean of face_db [T], psnr_track.face_psnr_frames), and the regions of `masks`
    (regions.region_masks per frame): their PSNR and their share of the frames' squared error; the
    eyes box on the frames whose blink [T] closes the lids."""
    pairs = list(zip(frames, real, strict=True))
    m = {"psnr_full": float(np.mean([image.psnr(a, b) for a, b in pairs])),
         "ssim_full": float(np.mean([image.ssim(a, b) for a, b in pairs])),
         "psnr_face": float(np.mean(face_db)),
         "ssim_face": float(np.mean([image.ssim(image.crop(a, box), image.crop(b, box)) for a, b in pairs]))}
    for name, value in regions.region_psnr(frames, real, masks).items():
        m[f"psnr_{name}"] = value if value is not None else NotComputed(f"no {name} pixels in the test frames")
    for name, value in regions.error_share(frames, real, masks).items():
        m[f"error_share_{name}"] = value if value is not None else NotComputed("the frames equal the real ones")
    closed = regions.eyes_closed_psnr(frames, real, masks, blink)
    m["psnr_eyes_closed"] = closed if closed is not None else NotComputed("no closed-lid frame in the test split")
    return m


def _lpips(frames, real, weights):
    if not weights:
        return NotComputed(quality.lpips_not_computed_reason())
    import torch

    from pdgs.trainer.losses import Lpips

    model = Lpips.load(weights)
    def t(img):
        return torch.as_tensor(img / 255.0, dtype=torch.float32)

    with torch.no_grad():
        return float(np.mean([float(model(t(a), t(b))) for a, b in zip(frames, real, strict=True)]))


def evaluate(target: Path, ds_path: Path, out_dir: Path, lpips_weights=None, niqe_params=None,
             video=True, speech: list[tuple[Path, Path | None]] = (), ladder_seconds: float | None = 30.0,
             source_video: Path | None = None) -> tuple[dict, list[LadderRow]]:
    """Measure a bundle, or a run (exported to a temporary bundle first): what the player shows.
    -> (metrics, closure ladder rows; none with `ladder_seconds=None`). `speech`: (file, transcript)
    pairs for the ladder's new-speech rows; `source_video` the dataset's video, for its "real video" row."""
    from pdgs.bundle_format import is_bundle
    from pdgs.trainer.export import export_bundle

    ds = load_dataset(ds_path)
    ids = np.asarray(ds.test_ids)
    if len(ids) == 0:
        raise PdgsError(f"{ds_path}: the test split is empty")
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: list[LadderRow] = []
    with tempfile.TemporaryDirectory() as tmp:
        bundle = Path(target) if is_bundle(target) else export_bundle(target, Path(tmp) / "bundle")
        rendered = render_bundle(bundle, ds, ids)
        m = measure(ds, ids, rendered, out_dir, lpips_weights, niqe_params, video)
        m["model_bytes"] = sum(p.stat().st_size for p in Path(bundle).iterdir())
        if ladder_seconds is not None:
            rows, gates = closure_ladder(Path(bundle), ds, list(speech), ladder_seconds, list(rendered.frames),
                                         source_video, rendered.deform)
            m.update(ladder_summary(rows))
            sheets = mouth_sheets(rows)
            for name in SHEETS:  # a sheet of an earlier report in this folder is not this one's
                if name in sheets:
                    write_png(out_dir / name, sheets[name])
                else:
                    (out_dir / name).unlink(missing_ok=True)
            if rendered.fusion == "gated":
                for (sp, _), g in zip(speech, gates, strict=True):
                    plot_gate(g["times"], g["gate"], g["intervals"], out_dir / f"gate_speech_{Path(sp).stem}.png",
                              title=f"Mean LFM gate activation on {Path(sp).name}")
            if speech:
                m.update(new_speech_gate(gates, rendered.fusion))
    return m, rows


def new_speech_gate(gates: list[dict], fusion: str) -> dict:
    """The LFM gate pooled over the new-speech rows ({"gate" [T], "intervals"} each, the ladder's),
    per phone class (eval/metrics/gate_classes.py: the frames' tokens by the frame-centre rule) ->
    {"new_speech_gate_std": ..., "new_speech_gate_CLASS": ...}; NotComputed without a gate."""
    from pdgs.eval.metrics.gate_classes import GATE_CLASSES, gate_by_class
    from pdgs.phonemes import tokens_for_frames

    keys = ["std", *GATE_CLASSES]
    if fusion != "gated":
        return {f"new_speech_gate_{k}": NotComputed(f"the {fusion} fusion has no gate") for k in keys}
    gate = np.concatenate([np.asarray(g["gate"], np.float64) for g in gates])
    tokens = np.concatenate([tokens_for_frames(g["intervals"], len(g["gate"])) for g in gates])
    by = gate_by_class(gate, tokens)
    return {f"new_speech_gate_{k}": (NotComputed(f"no {k} frame in the new speech") if by[k] is None else by[k])
            for k in keys}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pdgs-eval", description=__doc__.splitlines()[0],
                                 epilog="pdgs-eval --grid BUNDLE... --speech F --out grid.png: the phoneme x avatar "
                                        "grid (see pdgs-eval --grid --help)")
    ap.add_argument("target", nargs="?", help="a bundle (pdgs-export) or a pdgs-train run folder")
    ap.add_argument("dataset", help="the dataset folder (its test split is measured)")
    ap.add_argument("--out", required=True, help="report folder: metrics.json, report.md, side_by_side.mp4, gate.png, "
                    "lmd.png (the LMD of each test frame), mouths.png (the mouth at each /p b m/ and pause "
                    "of the ladder)")
    ap.add_argument("--compare", nargs="+", metavar="RUN",
                    help="several runs of this dataset in one table; VARIANT=RUN,RUN,... groups seeds of one "
                         "variant (mean and spread, and whether a difference exceeds the spread)")
    ap.add_argument("--reuse", action="store_true",
                    help="with --compare: a run whose REPORT/NAME/metrics.json exists is read, not measured again "
                         "(a killed comparison goes on; runs measured one by one are summarised)")
    ap.add_argument("--lpips-weights", nargs="+", metavar="FILE", help="AlexNet + LPIPS linear weights")
    ap.add_argument("--niqe-params", metavar="FILE", help="NIQE pristine parameters (.npz or MATLAB .mat)")
    ap.add_argument("--no-video", action="store_true", help="skip the side-by-side video")
    ap.add_argument("--speech", type=Path, action="append", metavar="FILE",
                    help="new speech for the closure ladder (repeatable)")
    ap.add_argument("--transcript", type=Path, action="append", metavar="FILE",
                    help="the transcript of each --speech, in order (default: the .txt beside it)")
    ap.add_argument("--ladder-seconds", type=float, default=30.0, metavar="S",
                    help="the closure ladder's clip rows and training-speech row use at most S seconds (30)")
    ap.add_argument("--source-video", type=Path, metavar="FILE",
                    help="the video DATASET was prepared from: a ladder row at its own frame rate")
    ap.add_argument("--no-ladder", action="store_true", help="skip the closure ladder")
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--grid" in argv:
        from pdgs.eval.grid import main as grid_main

        return grid_main(argv)
    args = ap.parse_args(argv)
    return exit_code_of("pdgs-eval", _run, args)


def sheet_lines(out: Path, ladder: list[LadderRow]) -> list[str]:
    """report.md's section with the mouth crop sheets the ladder wrote in `out` (no ladder: no lines)."""
    found = [name for name in SHEETS if ladder and (out / name).is_file()]
    if not found:
        return []
    return ["", "## Mouth crops", "", "The mouth at each /p b m/ segment's frame nearest closed and at each "
            "silence of 1 s or more, per stage of the ladder (docs/metrics.md \"Mouth crops\").", ""] + [
        f"![{name}]({name})" for name in found]


def _run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if not (args.compare or args.target):
        raise PdgsError("give a run folder, or --compare RUN RUN ...")
    speech = speech_pairs(args.speech, args.transcript)
    if args.ladder_seconds <= 0:
        raise PdgsError("--ladder-seconds must be positive")
    seconds = None if args.no_ladder else args.ladder_seconds
    if args.source_video is not None and not args.source_video.is_file():
        raise PdgsError(f"{args.source_video}: source video not found")
    runs = (ablation.parse_compare(args.compare) if args.compare
            else [("", Path(args.target).name if Path(args.target).is_dir() else Path(args.target).parent.name,
                   Path(args.target))])
    results, ladders = {}, {}
    for _, name, target in runs:
        sub = out / name if len(runs) > 1 else out
        if args.reuse and len(runs) > 1 and (sub / "metrics.json").is_file():
            print(f"pdgs-eval: reusing {sub / 'metrics.json'}", file=sys.stderr)
            results[name], _ = read_metrics(sub / "metrics.json")
            continue
        print(f"pdgs-eval: measuring {target}", file=sys.stderr)
        results[name], ladders[name] = evaluate(target, Path(args.dataset), sub, args.lpips_weights,
                                                args.niqe_params, not args.no_video, speech, seconds,
                                                args.source_video)
        if len(runs) > 1:
            write_report(sub, results[name], title=f"PD-GS evaluation: {name}", ladder=ladders[name])
    if len(runs) > 1:
        members: dict[str, list[str]] = {}
        for variant, name, _ in runs:
            members.setdefault(variant, []).append(name)
        extra = {}
        if any(len(m) > 1 for m in members.values()):  # seeds: each variant's mean and spread
            summary = ablation.summarize(results, members)
            found = ablation.verdicts(summary)
            extra = {"extra_json": {"ablation": {"variants": summary, "verdicts": found, "runs": members}},
                     "extra_lines": ablation.markdown(summary, found)}
        write_report(out, {"dataset": str(args.dataset)}, compare=results, title="PD-GS ablation", **extra)
    else:
        name = next(iter(results))
        write_report(out, results[name], title=f"PD-GS evaluation: {name}", ladder=ladders[name],
                     extra_lines=lmd_track.report_lines(out) + psnr_track.report_lines(out)
                     + sheet_lines(out, ladders[name]))
    print(out / "report.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
