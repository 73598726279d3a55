"""The closure ladder: where along the pipeline do lip closures get lost? The same closure statistics
(`pdgs.eval.metrics.closure`) on every stage of one avatar and its dataset, each beside the real
frames' values on the same frames:

  real video                      (with `source_video`) the source video at its own frame rate
  real frames                     the dataset's 25 fps frames (mediapipe)
  tracked landmarks               the dataset's smoothed landmarks (= the tracked mesh projected)
  render, tracked deformation     the avatar driven by the dataset's own per-frame residuals
  model, test split               the motion model on the test split's audio and phonemes
  model, training speech          the same on the training split (its first `seconds`)
  speech NAME                     new speech with its transcript (no real video: beside the real
                                  frames' values over the clip, the speaker's own)

Dataset rows use the dataset's real head poses and blinks; new speech is played at the reference
pose with open eyes. Everything is rendered by the torch-free player (what a user sees)."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pdgs.errors import PdgsError
from pdgs.eval.metrics import closure, mouth_crops
from pdgs.eval.metrics.closure import window_intervals
from pdgs.eval.metrics.result import NotComputed
from pdgs.eval.metrics.upper_face import upper_face_motion
from pdgs.eval.tracks import model_on_clip, real_poses
from pdgs.pixels import to_rgb8
from pdgs.timebase import FPS, frame_times

# docs/metrics.md: the targets, stated with the statistics they apply to
THRESHOLDS = {
    "closed_below": closure.CLOSED_BELOW,
    "tracked_render_vs_dataset_frames": 0.95,  # closure rate of the tracked render >= 0.95 x real frames'
    "model_own_speech_vs_real": 0.9,  # model on its own speech (test, training) >= 0.9 x real frames'
    "new_speech_closure_rate": 0.75,
    "new_speech_median_segment_min": 0.04,
    "new_speech_rest_gap": 0.05,
    "new_speech_open_vowel_vs_real": 0.9,
}


@dataclass
class LadderRow:
    """One stage: `stats` (closure.STAT_KEYS and "upper_face_motion") on `frames` frames described by
    `scope`, and `real`, the real frames' statistics on the same frames (for new speech: over the
    ladder's clip; the upper face's from the dataset's tracked residuals). `crops`: the stage's mouth
    tiles at its /p b m/ minima and pause centres (eval/metrics/mouth_crops.py), `real_crops` the
    real frames' on the same window where the stage has no row of its own for them (the test
    split); neither is in `to_dict`."""

    name: str
    scope: str
    frames: int
    stats: dict
    real: dict = field(default_factory=dict)
    crops: list = field(default_factory=list, repr=False)
    real_crops: list = field(default_factory=list, repr=False)

    def to_dict(self) -> dict:
        return {"row": self.name, "scope": self.scope, "frames": self.frames, **self.stats,
                "real": dict(self.real)}


def crops_on(frames, meshes, gap, intervals, first: int, fps: float = FPS) -> list[np.ndarray]:
    """The mouth tiles of a track [n] that starts at frame `first` of a clip with these intervals:
    each /p b m/ segment's closest frame (the first ones, so that the rest fit MAX_TILES), then each
    long silence's centre, then the open vowels' median and widest (mouth_crops). frames and meshes:
    indexable by the track's frame (frames may load on demand)."""
    ivs = window_intervals(intervals, first / fps, (first + len(gap)) / fps)
    rest = mouth_crops.pause_picks(gap, ivs, fps) + mouth_crops.open_vowel_picks(gap, ivs, fps)
    closures = mouth_crops.closure_picks(gap, ivs, fps)[:max(0, mouth_crops.MAX_TILES - len(rest))]
    return mouth_crops.row_tiles(frames, meshes, closures + rest)


class _DatasetFrames:
    """The dataset's frames [first, ...) by index, read when asked (a sheet needs a few of them)."""

    def __init__(self, ds, first: int):
        self.ds, self.first = ds, first

    def __getitem__(self, k: int) -> np.ndarray:
        return self.ds.frame(self.first + int(k))


def real_crops(ds, first: int, end: int, gap, intervals) -> list[np.ndarray]:
    """The real frames' mouth tiles on [first, end): their own closest frames, cut around the
    dataset's tracked landmarks (the frames' pixels)."""
    return crops_on(_DatasetFrames(ds, first), np.asarray(ds.landmarks)[first:end, :, :2], gap, intervals, first)


def stats_on(gap, width, intervals, first: int, fps: float = FPS, deform=None) -> dict:
    """closure_stats of a track [n] that starts at frame `first` of a clip with these intervals, and
    the upper-face motion of `deform` [n, V, 3] (the mesh motion shown; None: not computed)."""
    n = len(gap)
    stats = closure.closure_stats(gap, window_intervals(intervals, first / fps, (first + n) / fps), fps, width)
    return {**stats, "upper_face_motion": upper_face_motion(deform)}


class _Renderer:
    """The bundle's player and motion model, created once for all rows."""

    def __init__(self, bundle_path: Path):
        from pdgs.player.bundle import load_bundle
        from pdgs.player.motion import MotionModel
        from pdgs.player.play import BundlePlayer

        self.bundle = load_bundle(bundle_path)
        self.player = BundlePlayer(self.bundle)
        self.motion = MotionModel.of(self.bundle)

    def frames(self, deform, poses, torso=None) -> list[np.ndarray]:
        """RGB uint8 frames of deform [T, V, 3] (or None: no deformation) at poses [T, 4, 4] with
        the torso's motion [T, 3, 4] (None: the torso at the reference)."""
        def at(a, i):
            return None if a is None else a[i]

        return [to_rgb8(self.player.frame(at(deform, i), p, at(torso, i))) for i, p in enumerate(poses)]

    def seen(self, deform, poses, torso=None) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], np.ndarray]:
        """The frames rendered (as `frames`) and what mediapipe sees on them -> (gap [T], width [T],
        frames, meshes [T, 478, 2])."""
        frames = self.frames(deform, poses, torso)
        meshes = closure.track_meshes(frames)
        return (*closure.lip_measures(meshes), frames, meshes)


# What does not depend on the avatar is measured once per process: `pdgs-eval --compare` measures
# the same real frames and aligns the same speech for every run. Key -> result; the results are only read.
_MEMO: dict = {}


def _memo(key, compute):
    if key not in _MEMO:
        _MEMO[key] = compute()
    return _MEMO[key]


def _file_key(path) -> tuple:
    p = Path(path).resolve()
    return str(p), p.stat().st_mtime_ns


def real_track(ds, first: int, end: int) -> tuple[np.ndarray, np.ndarray]:
    """(gap, width) of the dataset's frames [first, end) at the dataset's size."""
    return _memo(("real", *_file_key(ds.root / "dataset.json"), first, end),
                 lambda: closure.track_frames(ds.frame(t) for t in range(first, end)))


def speech_inputs(speech: Path, transcript: Path | None):
    """New speech -> (features [T, 4, 81], phone intervals [(start s, end s, label)], tokens [T] int64,
    the phoneme info), as the player prepares it, keeping the intervals (their sub-frame timing)."""
    key = ("speech", *_file_key(speech), *(_file_key(transcript) if transcript is not None else ()))
    return _memo(key, lambda: _speech_inputs(speech, transcript))


def _speech_inputs(speech: Path, transcript: Path | None):
    from pdgs.features import compute_features
    from pdgs.phonemes import phonemes_for_audio, tokens_for_frames
    from pdgs.player.speech import load_speech_audio, read_transcript

    audio = load_speech_audio(speech)
    features = compute_features(audio)
    text = read_transcript(transcript) if transcript is not None else None
    intervals, info = phonemes_for_audio(audio, transcript=text)
    info = {**info, "audio": audio}
    return features, intervals, tokens_for_frames(intervals, len(features)).astype(np.int64), info


def source_video_track(path: Path, seconds: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(gap, width, fps) of the first `seconds` of a video at its own frame rate (imageio-ffmpeg's
    decoder, mediapipe on every frame). Its time 0 is the dataset's time 0 (pdgs-prepare cuts only
    the end)."""
    if not Path(path).is_file():
        raise PdgsError(f"{path}: source video not found")
    return _memo(("video", *_file_key(path), seconds), lambda: _video_track(path, seconds))


def _video_track(path: Path, seconds: float) -> tuple[np.ndarray, np.ndarray, float]:
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    fps, (w, h) = float(meta["fps"]), meta["size"]
    n_max = max(1, int(round(seconds * fps)))

    def frames():
        for i, buf in enumerate(gen):
            if i >= n_max:
                break
            yield np.frombuffer(buf, np.uint8).reshape(h, w, 3)

    try:
        gap, width = closure.track_frames(frames())
    finally:
        gen.close()
    return gap, width, fps


def _speech_row(r: _Renderer, speech: Path, transcript: Path | None, real: dict) -> tuple[LadderRow, dict]:
    """A new-speech row and what the gate plot needs ({"times", "gate", "intervals"})."""
    from pdgs.player.motion import playback_tracks

    features, intervals, tokens, info = speech_inputs(speech, transcript)
    t = len(features)
    poses, blink = playback_tracks(r.bundle, t, "still")
    deform, gate = r.motion.run(features, tokens, blink, audio=info["audio"])  # as pdgs-play shows it
    gap, width, frames, meshes = r.seen(deform, poses)
    scope = f"{t / FPS:.1f} s, phones: {info.get('source')}"
    stats = {**closure.closure_stats(gap, intervals, FPS, width), "upper_face_motion": upper_face_motion(deform)}
    row = LadderRow(f"speech {Path(speech).name}", scope, t, stats, real,
                    crops=crops_on(frames, meshes, gap, intervals, 0))
    return row, {"times": frame_times(t, centre=True), "gate": gate, "intervals": intervals}


def speech_pairs(speech: list[Path] | None, transcripts: list[Path] | None) -> list[tuple[Path, Path | None]]:
    """Pair each --speech with its --transcript (in order), or with the .txt beside it, or with none
    (phones from speech recognition, warned)."""
    speech, transcripts = list(speech or []), list(transcripts or [])
    if transcripts and len(transcripts) != len(speech):
        raise PdgsError(f"{len(speech)} --speech but {len(transcripts)} --transcript: give one per speech, "
                        "or none (then a .txt beside each speech file is used)")
    pairs = []
    for i, s in enumerate(speech):
        if not Path(s).is_file():
            raise PdgsError(f"{s}: speech file not found")
        tr = transcripts[i] if transcripts else Path(s).with_suffix(".txt")
        if not Path(tr).is_file():
            if transcripts:
                raise PdgsError(f"{tr}: transcript not found")
            print(f"pdgs-eval: warning: no transcript for {s} (no {tr.name}): phones from speech recognition",
                  file=sys.stderr)
            tr = None
        pairs.append((Path(s), tr))
    return pairs


def closure_ladder(bundle_path: Path, ds, speech: list[tuple[Path, Path | None]] = (), seconds: float = 30.0,
                   test_frames: list[np.ndarray] | None = None, source_video: Path | None = None,
                   test_deform: np.ndarray | None = None) -> tuple[list[LadderRow], list[dict]]:
    """The ladder rows (see the module text) and, per new speech, its gate track. `seconds` bounds the
    clip rows (the first `seconds` of the dataset) and the training-speech row (the first `seconds`
    of the training split). `test_frames`: the test split already rendered by the model (reused), and
    `test_deform` [T, V, 3] the deformation they show (else the motion model is run again for it).
    `source_video`: the video the dataset was prepared from, for the "real video" row."""
    n_cap = max(1, int(round(seconds * FPS)))
    ivs = ds.phone_intervals
    clip = (0, min(ds.n_frames, n_cap))
    train_ids, test_ids = np.asarray(ds.train_ids), np.asarray(ds.test_ids)
    train = (int(train_ids[0]), int(train_ids[0]) + min(len(train_ids), n_cap)) if len(train_ids) else None
    test = (int(test_ids[0]), int(test_ids[-1]) + 1) if len(test_ids) else None

    def real(w):  # a window inside the clip is a slice of the clip's track (real_track keeps each one)
        a, b = w
        if a >= clip[0] and b <= clip[1]:
            g, wd = real_track(ds, *clip)
            return g[a - clip[0]:b - clip[0]], wd[a - clip[0]:b - clip[0]]
        return real_track(ds, a, b)

    residuals = np.asarray(ds.residuals, np.float32)

    def real_stats(w):  # the real frames, and the upper face of their tracked mesh
        return stats_on(*real(w), ivs, w[0], deform=residuals[w[0]:w[1]])

    def scope(w, what):
        return f"{what}, frames {w[0]}-{w[1] - 1} ({(w[1] - w[0]) / FPS:.1f} s)"

    r = _Renderer(bundle_path)
    rows: list[LadderRow] = []
    clip_real = real_stats(clip)
    if source_video is not None:
        gap, width, fps = source_video_track(source_video, (clip[1] - clip[0]) / FPS)
        stats = {**closure.closure_stats(gap, window_intervals(ivs, 0.0, len(gap) / fps), fps, width),
                 "upper_face_motion": NotComputed("no mesh tracked at the video's rate")}
        rows.append(LadderRow("real video", f"{Path(source_video).name} at {fps:g} fps, first {len(gap) / fps:.1f} s",
                              len(gap), stats, clip_real))
    rows.append(LadderRow("real frames", scope(clip, "dataset frames"), clip[1] - clip[0], clip_real, clip_real,
                          crops=real_crops(ds, *clip, real(clip)[0], ivs)))
    lm = np.asarray(ds.landmarks)[clip[0]:clip[1]]
    sl = slice(*clip)
    rows.append(LadderRow("tracked landmarks", scope(clip, "smoothed landmarks"), clip[1] - clip[0],
                          stats_on(*closure.lip_measures(lm), ivs, clip[0], deform=residuals[sl]), clip_real))
    poses = real_poses(r.bundle, ds)
    torso = r.bundle.torso_motion  # the real frames' torso, as their real head poses
    if residuals.shape[1] != r.bundle.num_vertices:
        rows.append(LadderRow("render, tracked deformation", "not rendered", 0, _not(
            f"the dataset has {residuals.shape[1]} vertices, the bundle {r.bundle.num_vertices}"), clip_real))
    else:
        gap, width, frames, meshes = r.seen(residuals[sl], poses[sl], torso[sl])
        rows.append(LadderRow("render, tracked deformation", scope(clip, "dataset residuals, real poses"),
                              clip[1] - clip[0], stats_on(gap, width, ivs, clip[0], deform=residuals[sl]), clip_real,
                              crops=crops_on(frames, meshes, gap, ivs, clip[0])))
    for name, w, frames, deform in (("model, test split", test, test_frames, test_deform),
                                    ("model, training speech", train, None, None)):
        if w is None:
            continue
        sl = slice(*w)
        if deform is None:
            deform = model_on_clip(r.motion, ds, *w)[0]
        if frames is None:
            gap, width, frames, meshes = r.seen(deform, poses[sl], torso[sl])
        else:
            meshes = closure.track_meshes(frames)
            gap, width = closure.lip_measures(meshes)
        own = w[0] >= clip[0] and w[1] <= clip[1]  # inside the clip: the real frames' row shows them
        rows.append(LadderRow(name, scope(w, "dataset audio and phones, real poses"), w[1] - w[0],
                              stats_on(gap, width, ivs, w[0], deform=deform), real_stats(w),
                              crops=crops_on(frames, meshes, gap, ivs, w[0]),
                              real_crops=[] if own else real_crops(ds, *w, real(w)[0], ivs)))
    gates = []
    for sp, tr in speech:
        print(f"pdgs-eval: ladder: speech {sp}", file=sys.stderr)
        row, gate = _speech_row(r, sp, tr, clip_real)
        rows.append(row)
        gates.append(gate)
    return rows, gates


SHEETS = ("mouths.png", "mouths_speech.png")  # the dataset's stages, the new speech
SHEET_TITLE = ("/p b m/: each segment's frame nearest closed; pause: the centre of each silence of 1 s or more; "
               "then two open vowels' centres, the median and the widest; lip gap / mouth width, closed below 0.06")


def mouth_sheets(rows: list[LadderRow]) -> dict[str, np.ndarray]:
    """The ladder's mouth crops as sheets (mouth_crops.compose_sheet) -> {file name: image}:
    "mouths.png" the dataset's stages (a row each, the real test frames before the model's), and
    "mouths_speech.png" a row per new speech; a sheet with no tiles is left out."""
    dataset, speech = [], []
    for r in rows:
        if r.name.startswith("speech "):
            if r.crops:
                speech.append((r.name[len("speech "):], r.crops))
            continue
        if r.real_crops:
            dataset.append((f"real frames, {r.name.split(', ')[-1]}", r.real_crops))
        if r.crops:
            dataset.append((r.name, r.crops))
    return {name: mouth_crops.compose_sheet(sheet, SHEET_TITLE)
            for name, sheet in zip(SHEETS, (dataset, speech), strict=True) if sheet}


def _not(reason: str) -> dict:
    nc = NotComputed(reason)
    return {**{k: (0 if k == "n_segments" else nc) for k in closure.STAT_KEYS}, "upper_face_motion": nc}


def ladder_summary(rows: list[LadderRow]) -> dict:
    """Flat report keys: closure_rate / median_segment_min of the model on the test split beside the
    real frames' there; train_speech_closure_rate; over the new speech rows the mean of their
    closure rates, the pooled rate (closed segments / segments) and segment count, and the median of
    their median segment minima, of their open-vowel gaps, of their lip jitter and of their upper-face
    motion, and that motion over the speaker's own (new_speech_upper_face_vs_real)."""
    out: dict = {}
    by = {r.name: r for r in rows}
    if "model, test split" in by:
        t = by["model, test split"]
        out["closure_rate"] = t.stats["closure_rate"]
        out["closure_rate_real"] = t.real["closure_rate"]
        out["median_segment_min"] = t.stats["median_segment_min"]
    if "model, training speech" in by:
        out["train_speech_closure_rate"] = by["model, training speech"].stats["closure_rate"]
    speech = [r.stats for r in rows if r.name.startswith("speech ")]
    if speech:
        none = NotComputed("no new speech with a measured /p b m/ segment")
        scored = [s for s in speech if not isinstance(s["closure_rate"], NotComputed) and s["n_segments"] > 0]
        out["new_speech_closure_rate"] = float(np.mean([s["closure_rate"] for s in scored])) if scored else none
        n = sum(s["n_segments"] for s in scored)
        out["new_speech_pooled_closure"] = (sum(s["closure_rate"] * s["n_segments"] for s in scored) / n
                                            if n else none)
        out["new_speech_segments"] = n
        for key in ("median_segment_min", "open_vowel_gap", "lip_jitter", "upper_face_motion"):
            values = [s[key] for s in speech if key in s and not isinstance(s[key], NotComputed)]
            out[f"new_speech_{key}"] = (float(np.median(values)) if values
                                        else NotComputed(f"no {key.replace('_', ' ')} on the new speech"))
        own = next((r.real.get("upper_face_motion") for r in rows if r.name.startswith("speech ")), None)
        moved = out["new_speech_upper_face_motion"]
        out["new_speech_upper_face_vs_real"] = (
            moved / own if isinstance(own, float) and own > 0 and not isinstance(moved, NotComputed)
            else NotComputed("no upper-face motion of the speaker's own or of the new speech"))
    return out
