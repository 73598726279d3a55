"""The preparation stages in order (decode, track, face, masks, features, phonemes, split, preview)
and the `prepare()` call that runs them and writes the `dataset.json` manifest last."""

from __future__ import annotations

import json
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from pdgs.atomic import atomic_dir, atomic_write_text
from pdgs.errors import PdgsError
from pdgs.features import compute_features, feature_info, load_audio, write_wav16
from pdgs.png import png_bytes, write_png
from pdgs.trainer.prepare import facemodel, framing, media, rest, topology
from pdgs.trainer.prepare.config import PrepareConfig
from pdgs.trainer.prepare.dataset import FORMAT_VERSION
from pdgs.trainer.prepare.stages import Stage, StageRunner, file_digest
from pdgs.trainer.prepare.track import FaceTracker, fill_gaps, smooth_landmarks


@dataclass
class Context:
    video: Path
    out: Path
    cfg: PrepareConfig
    audio: Path | None = None
    transcript: Path | None = None
    textgrid: Path | None = None
    progress: bool = True
    digests: dict = field(default_factory=dict)
    asr: object = None  # pdgs.phonemes.asr.AsrChoice (verified in prepare()); None with a TextGrid

    def bar(self, total, desc):
        return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, disable=not self.progress,
                    leave=False, dynamic_ncols=True)

    def n_frames(self) -> int:
        return json.loads((self.out / "stages" / "decode.json").read_text())["info"]["n_frames"]

    def frames(self, desc):
        n = self.n_frames()
        with self.bar(n, desc) as bar:
            for t in range(n):
                img = cv2.imread(str(self.out / "frames" / f"{t:06d}.jpg"), cv2.IMREAD_COLOR)
                if img is None:
                    raise PdgsError(f"{self.out}/frames/{t:06d}.jpg: missing frame (use --force decode)")
                yield t, img[:, :, ::-1]
                bar.update(1)


def run_decode(ctx: Context) -> dict:
    cfg = ctx.cfg
    info = media.probe(ctx.video)
    if ctx.audio is None and not info.has_audio:
        raise PdgsError(f"{ctx.video}: the video has no audio track; pass the speech with --audio FILE")
    # the crop (framing.py): one square for the whole video, placed from the face on a subsample
    crop, faces, crop_warnings = framing.decide(ctx.video, info, cfg.crop, cfg.size, cfg.max_seconds)
    n = 0
    with atomic_dir(ctx.out / "frames") as tmp:
        est = int(min(info.duration, cfg.max_seconds or 1e9) * cfg.FPS) or None
        with ctx.bar(est, "decode") as bar:
            for rgb in media.stream_frames(ctx.video, cfg.size, crop.box, cfg.FPS, cfg.max_seconds,
                                           frame=(info.width, info.height)):
                ok, buf = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
                (tmp / f"{n:06d}.jpg").write_bytes(buf.tobytes())
                n += 1
                bar.update(1)
        if n == 0:
            raise PdgsError(f"{ctx.video}: no video frames decoded")
        audio = load_audio(ctx.audio if ctx.audio is not None else ctx.video, cfg.SAMPLE_RATE)
        if cfg.max_seconds is not None:
            audio = audio[: int(round(cfg.max_seconds * cfg.SAMPLE_RATE))]
        # The source's own duration: resampling to 25 fps rounds the frame count up by up to a frame.
        video_s = info.duration if info.duration > 0 else n / cfg.FPS
        if cfg.max_seconds is not None:
            video_s = min(video_s, cfg.max_seconds)
        audio_s = audio.size / cfg.SAMPLE_RATE
        # one frame of the source plus one of the output: what frame-rate resampling can shift
        tol = 1.0 / cfg.FPS + 1.0 / info.fps
        if abs(video_s - audio_s) > tol:
            src = ctx.audio or ctx.video
            raise PdgsError(f"audio ({src}: {audio_s:.2f} s) and video ({ctx.video}: {video_s:.2f} s)"
                            f" differ by {abs(video_s - audio_s):.2f} s, more than a frame")
        spf = cfg.SAMPLE_RATE // cfg.FPS
        fitted = np.zeros(n * spf, np.float32)
        fitted[: min(audio.size, fitted.size)] = audio[: fitted.size]
        write_wav16(ctx.out / "audio.wav", fitted, cfg.SAMPLE_RATE)
    return {"n_frames": n, "source": {"width": info.width, "height": info.height, "fps": info.fps,
                                      "duration": info.duration, "has_audio": info.has_audio,
                                      "rotation": info.rotation},
            "crop": crop.as_dict(), "faces": framing.faces_summary(faces), "warnings": crop_warnings,
            "audio_seconds_raw": audio_s,
            "length_difference_s": round(audio_s - video_s, 4)}


def run_track(ctx: Context) -> dict:
    cfg = ctx.cfg
    n = ctx.n_frames()
    lm = np.full((n, topology.N_VERTICES, 3), np.nan, np.float32)
    detected = np.zeros(n, bool)
    max_faces, multi = 0, []
    tracker = FaceTracker()
    try:
        for t, rgb in ctx.frames("track"):
            got = tracker.track(rgb)
            if got is not None:
                lm[t], detected[t] = got, True
            if t % cfg.FPS == 0:  # a sparse check for other people in the picture
                k = tracker.count_faces(rgb)
                max_faces = max(max_faces, k)
                if k > 1:
                    multi.append(t)
    finally:
        tracker.close()
    gaps = fill_gaps(lm, detected, cfg.max_gap)
    # the head's motion and slow points smoothed, lips and eyelids as tracked (closures, blinks)
    lm = smooth_landmarks(lm, cfg.landmark_sigma, topology.RIGID_IDS, topology.sharp_ids())
    warnings = []
    if multi:
        warnings.append(f"several faces seen (e.g. frames {multi[:5]}): tracking the main one")
    if gaps:
        warnings.append(f"no face in {sum(b - a + 1 for a, b in gaps)} frame(s), interpolated: "
                        + ", ".join(f"{a}-{b}" for a, b in gaps))
    with atomic_dir(ctx.out / "track") as tmp:
        np.save(tmp / "landmarks.npy", lm)
        np.save(tmp / "detected.npy", detected)
        atomic_write_text(tmp / "track.json", json.dumps(
            {"filled_gaps": gaps, "frames_detected": int(detected.sum()), "max_faces": max_faces,
             "multi_face_frames": multi}, indent=1) + "\n")
    return {"frames_detected": int(detected.sum()), "filled_gaps": gaps, "max_faces": max_faces,
            "warnings": warnings}


def intrinsics(cfg: PrepareConfig) -> dict:
    f = facemodel.focal_for_fov(cfg.size, cfg.fov_deg)
    c = (cfg.size - 1) / 2.0
    return {"width": cfg.size, "height": cfg.size, "fx": f, "fy": f, "cx": c, "cy": c}


def run_face(ctx: Context) -> dict:
    cfg = ctx.cfg
    lm = np.load(ctx.out / "track" / "landmarks.npy", mmap_mode="r")  # [T, 478, 3] float32, never whole in float64
    intr = intrinsics(cfg)
    f, c = intr["fx"], intr["cx"]
    gap = rest.lip_gap(lm)
    pauses = rest.pause_frames(rest.frame_levels(load_audio(ctx.out / "audio.wav", cfg.SAMPLE_RATE), len(lm)),
                               cfg.FPS)
    rest_ids, rest_source = rest.rest_frames(gap, pauses)
    model = facemodel.build_face_model(lm, f, c, cfg.pose_sigma, cfg.n_basis, rest_ids)
    neutral, residuals, pose = model["neutral"], model["residuals"], model["head_pose"]
    openness = facemodel.eye_openness(neutral, residuals)
    blink = facemodel.blink_signal(openness)
    tris = topology.oriented_triangles(neutral)
    lips = topology.lip_ids()
    err = facemodel.reprojection_errors(lm, pose, f, c, lambda fr: neutral + residuals[fr])
    err_pca = facemodel.reprojection_errors(lm, pose, f, c, lambda fr: neutral + np.einsum(
        "tk,knd->tnd", model["weights"][fr], model["basis"]))
    with atomic_dir(ctx.out / "face") as tmp:
        np.save(tmp / "neutral.npy", neutral)
        np.save(tmp / "triangles.npy", tris)
        np.save(tmp / "residuals.npy", residuals)
        np.save(tmp / "basis.npy", model["basis"])
        np.save(tmp / "weights.npy", model["weights"])
        np.save(tmp / "head_pose.npy", pose)
        np.save(tmp / "articulation_ids.npy", topology.articulation_ids(neutral))
        np.save(tmp / "blink.npy", blink)
        np.save(tmp / "eye_openness.npy", openness)
    with atomic_dir(ctx.out / "lips") as tmp:
        np.save(tmp / "landmarks2d.npy", np.asarray(lm[:, lips, :2], np.float32))
        np.save(tmp / "vertex_ids.npy", lips)
    atomic_write_text(ctx.out / "camera.json", json.dumps(intr, indent=1) + "\n")
    return {"triangles": len(tris), "basis_explained": round(model["explained"], 4),
            "rigid_rms_m": round(model["rigid_rms"], 5),
            "reprojection_px": {"mesh_max": float(err.max()), "pca_mean": float(err_pca.mean()),
                                "pca_lips_mean": float(err_pca[:, lips].mean())},
            "blinks": int(np.sum(np.diff((blink > 0.5).astype(int)) == 1)),
            "rest": {"source": rest_source, "frames": len(rest_ids), "pause_frames": int(pauses.sum()),
                     "neutral_gap": round(float(rest.lip_gap(facemodel.project(
                         neutral[None].astype(np.float64), pose[rest_ids[:1]], f, c))[0]), 4)}}


def run_masks(ctx: Context) -> dict:
    from pdgs.trainer.prepare.masks import PersonSegmenter, background_plate, face_mask, mouth_mask
    cfg = ctx.cfg
    n = ctx.n_frames()
    lm = np.load(ctx.out / "track" / "landmarks.npy", mmap_mode="r")
    step = max(1, n // cfg.background_samples)
    samples, sample_masks = [], []
    seg = PersonSegmenter()
    # PNG encoding (zlib) releases the GIL: a writer thread overlaps it with segmentation
    pool = ThreadPoolExecutor(max_workers=1)
    pending = []

    def write(path, img):
        path.write_bytes(png_bytes(img, level=1))  # inside the atomic folder: no per-file rename

    try:
        with atomic_dir(ctx.out / "masks") as tmp:
            for kind in ("person", "face", "mouth"):
                (tmp / kind).mkdir()
            for t, rgb in ctx.frames("masks"):
                person = seg.person(np.ascontiguousarray(rgb))
                pts = np.asarray(lm[t, :, :2])
                name = f"{t:06d}.png"
                pending.append(pool.submit(write, tmp / "person" / name, person))
                pending.append(pool.submit(write, tmp / "face" / name, face_mask(pts, cfg.size)))
                pending.append(pool.submit(write, tmp / "mouth" / name, mouth_mask(pts, cfg.size)))
                while len(pending) > 24:  # bounded queue: memory stays flat
                    pending.pop(0).result()
                if t % step == 0 and len(samples) < cfg.background_samples:
                    samples.append(rgb.copy())
                    sample_masks.append(person)
            for fut in pending:
                fut.result()
            plate, inpainted = background_plate(samples, sample_masks)
            write_png(ctx.out / "background.png", plate)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        seg.close()
    motion = framing.background_motion(samples, sample_masks, [i * step for i in range(len(samples))], plate)
    return {"background_samples": len(samples), "background_inpainted_share": round(inpainted, 4),
            "background_motion": motion, "warnings": framing.background_motion_warnings(motion)}


def run_features(ctx: Context) -> dict:
    import soundfile
    audio = soundfile.read(str(ctx.out / "audio.wav"), dtype="float32")[0]
    feats = compute_features(audio, ctx.n_frames())
    with atomic_dir(ctx.out / "features") as tmp:
        np.save(tmp / "audio_features.npy", feats)
        atomic_write_text(tmp / "features.json", json.dumps(feature_info(), indent=1) + "\n")
    return {"shape": list(feats.shape)}


def run_phonemes(ctx: Context) -> dict:
    import soundfile

    from pdgs.phonemes import (
        PHONES,
        VOCAB_VERSION,
        Tier,
        phonemes_for_audio,
        tokens_for_frames,
        write_textgrid,
    )
    audio = soundfile.read(str(ctx.out / "audio.wav"), dtype="float32")[0]
    text = None
    if ctx.transcript is not None:
        try:
            text = ctx.transcript.read_text(encoding="utf-8", errors="replace")
        except OSError as exc:
            raise PdgsError(f"{ctx.transcript}: cannot read transcript ({exc.strerror})") from None
    with ctx.bar(1, "phonemes") as bar:
        intervals, info = phonemes_for_audio(audio, transcript=text, textgrid=ctx.textgrid, asr=ctx.asr)
        bar.update(1)
    n = ctx.n_frames()
    tokens = tokens_for_frames(intervals, n, ctx.cfg.FPS)
    duration = audio.size / ctx.cfg.SAMPLE_RATE
    with atomic_dir(ctx.out / "phonemes") as tmp:
        np.save(tmp / "frame_tokens.npy", tokens)
        atomic_write_text(tmp / "phonemes.json", json.dumps(
            {"vocab_version": VOCAB_VERSION, "vocabulary": list(PHONES),
             "intervals": [[round(s, 4), round(e, 4), lab] for s, e, lab in intervals], "info": info},
            indent=1) + "\n")
        words = [(float(s), float(e), str(w)) for s, e, w in info.get("words", [])]
        write_textgrid(tmp / "alignment.TextGrid",
                       [Tier("words", tuple((max(0.0, s), min(duration, e), w) for s, e, w in words)),
                        Tier("phones", tuple(intervals))], 0.0, duration)
    warnings = [f"phonemes: {w}" for w in info["warnings"]]
    return {"source": info["source"], "n_intervals": len(intervals), "asr": info.get("asr"), "warnings": warnings}


def run_split(ctx: Context) -> dict:
    n = ctx.n_frames()
    n_test = max(1, int(round(n * ctx.cfg.test_fraction))) if n > 1 else 0
    split = {"n_frames": n, "train": [0, n - n_test], "test": [n - n_test, n]}
    atomic_write_text(ctx.out / "split.json", json.dumps(split, indent=1) + "\n")
    return split


def run_preview(ctx: Context) -> dict:
    from pdgs.trainer.prepare.preview import phoneme_plot, preview_image
    preview_image(ctx.out, ctx.out / "preview" / "preview.png")
    phoneme_plot(ctx.out, ctx.out / "preview" / "phonemes.png")
    framing.crop_preview(ctx.video, json.loads((ctx.out / "stages" / "decode.json").read_text())["info"],
                         ctx.out / "preview" / "crop.png")
    return {}


def _cfg(*names):
    return lambda ctx: {k: getattr(ctx.cfg, k) for k in names}


# phonemes (pocketsphinx, one thread) runs in a second process beside tracking and masks
STAGES = [
    Stage("decode", 2, (), ("frames", "audio.wav"), run_decode,
          lambda ctx: {**_cfg("size", "max_seconds", "crop", "jpeg_quality")(ctx), "inputs": ctx.digests}),
    Stage("phonemes", 1, ("decode",), ("phonemes",), run_phonemes,
          lambda ctx: {**{k: ctx.digests.get(k) for k in ("transcript", "textgrid")},
                       "asr": ctx.asr.key() if ctx.asr is not None else None}, background=True),
    Stage("features", 1, ("decode",), ("features",), run_features,
          lambda ctx: {"feature": feature_info()}),
    Stage("split", 1, ("decode",), ("split.json",), run_split, _cfg("test_fraction")),
    Stage("track", 2, ("decode",), ("track",), run_track, _cfg("max_gap", "landmark_sigma")),
    Stage("face", 2, ("decode", "track"), ("face", "lips", "camera.json"), run_face,
          _cfg("fov_deg", "pose_sigma", "n_basis")),
    Stage("masks", 2, ("decode", "track"), ("masks", "background.png"), run_masks,
          _cfg("background_samples")),
    Stage("preview", 2, ("face", "masks", "phonemes"), ("preview",), run_preview),
]
STAGE_NAMES = tuple(s.name for s in STAGES)


def _check_readable(path: Path | None, what: str) -> None:
    if path is not None and not path.is_file():
        raise PdgsError(f"{path}: {what} not found")


def prepare(video, out, cfg: PrepareConfig | None = None, audio=None, transcript=None, textgrid=None,
            force=(), progress: bool = True, log=None, made_by: dict | None = None) -> StageRunner:
    """Run every stage (skipping those up to date) and write `dataset.json`. Returns the runner, whose
    `ran` / `skipped` lists name the stages. made_by: the command's provenance (pdgs.provenance.record),
    kept in the manifest so that a bundle can say how its dataset was made."""
    cfg = cfg or PrepareConfig()
    ctx = Context(Path(video), Path(out), cfg, Path(audio) if audio else None,
                  Path(transcript) if transcript else None, Path(textgrid) if textgrid else None, progress)
    if transcript is not None and textgrid is not None:
        raise PdgsError("give --transcript or --textgrid, not both")
    _check_readable(ctx.video, "video")
    _check_readable(ctx.audio, "audio file")
    _check_readable(ctx.transcript, "transcript")
    _check_readable(ctx.textgrid, "TextGrid")
    for name, p in (("video", ctx.video), ("audio", ctx.audio), ("transcript", ctx.transcript),
                    ("textgrid", ctx.textgrid)):
        ctx.digests[name] = file_digest(p) if p is not None else None
    if ctx.textgrid is None:  # the recogniser (and its model file's check) before any work
        from pdgs.phonemes.asr import choose_asr
        ctx.asr = choose_asr(cfg.asr, cfg.asr_model)
    unknown = set(force) - set(STAGE_NAMES) - {"all"}
    if unknown:
        raise PdgsError(f"--force: unknown stage {sorted(unknown)[0]!r} (stages: {', '.join(STAGE_NAMES)})")
    force = set(STAGE_NAMES) if "all" in force else set(force)
    ctx.out.mkdir(parents=True, exist_ok=True)
    runner = StageRunner(ctx.out, STAGES, force, log)
    try:
        runner.run_all(ctx)
    finally:
        runner.close()
    warnings = [w for name in STAGE_NAMES for w in runner.infos[name].get("warnings", [])]
    manifest = {
        "format_version": FORMAT_VERSION, "n_frames": ctx.n_frames(), "fps": cfg.FPS, "size": cfg.size,
        "sample_rate": cfg.SAMPLE_RATE, "intrinsics": intrinsics(cfg), "config": asdict(cfg),
        "feature": feature_info(), "stages": {n: runner.keys[n] for n in STAGE_NAMES},
        "info": runner.infos, "warnings": warnings,
        "crop": runner.infos["decode"]["crop"],  # the square cut from the upright source (framing.py)
        "inputs": {"video": str(ctx.video), "audio": str(ctx.audio) if ctx.audio else None,
                   "transcript": str(ctx.transcript) if ctx.transcript else None,
                   "textgrid": str(ctx.textgrid) if ctx.textgrid else None},
    }
    if made_by is not None:
        manifest["made_by"] = made_by
    atomic_write_text(ctx.out / "dataset.json", json.dumps(manifest, indent=1, default=str) + "\n")
    return runner
