"""Per-frame motion for playback: the bundle's ONNX motion generator on onnxruntime (CPU), run in
blocks with context so memory stays flat on long speech, and the looped pose and blink tracks."""

from __future__ import annotations

import os

import numpy as np

from pdgs.errors import FormatError
from pdgs.timebase import SAMPLES_PER_FRAME

BLOCK_FRAMES = 250  # 10 s of frames per onnxruntime call


class MotionModel:
    """motion.onnx: (audio [1, T, F], phonemes [1, T], blink [1, T]) -> (deform [1, T, V, 3], gate [1, T])."""

    def __init__(self, path: str | os.PathLike, receptive_field: int, threads: int | None = None,
                 history: int | None = None, lookahead: int | None = None):
        """receptive_field: frames of context of the model, from the bundle's manifest (the export
        reads it off the model); never assumed here. history / lookahead: the past / future frames
        one output depends on (bundle.history / bundle.lookahead; default receptive_field // 2)."""
        import onnxruntime as ort
        from onnxruntime.capi import onnxruntime_pybind11_state as ort_state

        # onnxruntime's load errors derive from Exception directly, not from RuntimeError
        load_errors = (RuntimeError, ort_state.Fail, ort_state.InvalidProtobuf, ort_state.NoSuchFile,
                       ort_state.InvalidGraph)
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        opts.log_severity_level = 3  # warnings about unused initialisers are not the user's business
        try:
            self.session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        except load_errors as exc:
            raise FormatError(f"{path}: onnxruntime cannot load the model ({str(exc).splitlines()[0]})") from None
        names = {i.name for i in self.session.get_inputs()}
        if names != {"audio", "phonemes", "blink"}:
            raise FormatError(f"{path}: inputs {sorted(names)}, expected audio, phonemes, blink")
        audio_input = next(i for i in self.session.get_inputs() if i.name == "audio")
        self.feature_dim = audio_input.shape[2]  # an int, or a name if the model left it free
        # Frames of context before and after a block, plus one for safety.
        self.history = (receptive_field // 2 if history is None else history) + 1
        self.lookahead = (receptive_field // 2 if lookahead is None else lookahead) + 1

    @classmethod
    def of(cls, bundle, threads: int | None = None) -> MotionModel:
        """The motion model of a loaded bundle (player.bundle.Bundle), with its context sizes."""
        return cls(bundle.motion_path, bundle.receptive_field, threads, bundle.history, bundle.lookahead)

    def run(self, features: np.ndarray, tokens: np.ndarray, blink: np.ndarray,
            block: int = BLOCK_FRAMES, audio: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """features [T, 4, 81] (or [T, F]), tokens [T], blink [T] -> deform [T, V, 3], gate [T] float32.

        Blocks of `block` frames each see `history` frames more before and `lookahead` after and keep
        their centre, which equals one run over the whole sequence (the model is convolutional in time).
        audio [S] (16 kHz, the samples the features came from): the face rests in its pauses
        (`pause_weights`), as the player shows it; None: the model's output as it is."""
        t = len(features)
        rows = np.ascontiguousarray(np.asarray(features, np.float32).reshape(t, -1))
        if isinstance(self.feature_dim, int) and rows.shape[1] != self.feature_dim:
            raise FormatError(f"the motion model takes {self.feature_dim} features per frame, got {rows.shape[1]}")
        if len(tokens) != t or len(blink) != t:
            raise ValueError(f"features, tokens and blink must have the same length, got {t}, {len(tokens)}, "
                             f"{len(blink)}")
        tokens = np.asarray(tokens, np.int64)
        blink = np.asarray(blink, np.float32)
        deforms, gates = [], []
        for start in range(0, max(t, 1), block):
            end = min(t, start + block)
            lo, hi = max(0, start - self.history), min(t, end + self.lookahead)
            d, g = self.session.run(["deform", "gate"], {"audio": rows[None, lo:hi], "phonemes": tokens[None, lo:hi],
                                                         "blink": blink[None, lo:hi]})
            deforms.append(d[0, start - lo:end - lo])
            gates.append(g[0, start - lo:end - lo])
        deform = np.concatenate(deforms).astype(np.float32)
        if audio is not None:
            deform *= pause_weights(audio, t)[:, None, None]
        return deform, np.concatenate(gates).astype(np.float32)


# The rest face in pauses (offline and live alike): a frame is quiet when its own samples are below
# -50 dBFS or QUIET_BELOW_DB under the speech level (the 95th percentile of the frame levels: the
# whole clip's offline, the last 30 s live; a recording's noise floor is not silence), and a run of
# at least QUIET_FRAMES quiet frames is a pause. The deformation eases to zero there by REST_EASE
# of the way per frame, and back (offline starting before the speech resumes, as people open to speak).
QUIET_DBFS = -50.0
QUIET_BELOW_DB = 28.0
QUIET_FRAMES = 12  # 0.48 s: a breath between phrases is not a rest
REST_EASE = 0.5
LEVELS_BEFORE_RELATIVE = 25  # a second of frame levels before the relative rule applies


def frame_levels_db(audio: np.ndarray, n_frames: int) -> np.ndarray:
    """Level in dBFS [T] of each frame's own 640 samples (silence past the end)."""
    a = np.zeros(n_frames * SAMPLES_PER_FRAME, np.float64)
    x = np.asarray(audio, np.float64)[: a.size]
    a[: x.size] = x
    return 10.0 * np.log10(np.mean(a.reshape(n_frames, SAMPLES_PER_FRAME) ** 2, axis=1) + 1e-20)


def quiet_below(levels_db: np.ndarray) -> float:
    """The level under which a frame is quiet, from the levels of the speech heard (dBFS)."""
    if len(levels_db) < LEVELS_BEFORE_RELATIVE:
        return QUIET_DBFS
    return max(QUIET_DBFS, float(np.percentile(levels_db, 95)) - QUIET_BELOW_DB)


def pause_weights(audio: np.ndarray, n_frames: int) -> np.ndarray:
    """[T] float32 in [0, 1]: 1 where the avatar moves, 0 in pauses (runs of >= QUIET_FRAMES quiet
    frames), eased in both directions (the max of a forward and a backward exponential ease)."""
    levels = frame_levels_db(audio, n_frames)
    quiet = levels < quiet_below(levels)
    target = np.ones(n_frames)
    t = 0
    while t < n_frames:
        if quiet[t]:
            end = t
            while end < n_frames and quiet[end]:
                end += 1
            if end - t >= QUIET_FRAMES:
                target[t:end] = 0.0
            t = end
        else:
            t += 1

    def ease(values):
        out, w = np.empty(n_frames), 1.0
        for i, v in enumerate(values):
            out[i] = w = ease_step(w, v)
        return out

    return np.maximum(ease(target), ease(target[::-1])[::-1]).astype(np.float32)


def loop_index(k, first: int, end: int):
    """Track index of frame(s) k (int or int array) looping [first, end) back and forth: first, ...,
    end-1, end-2, ..., first+1, first, ... (no jump and no repeated frame at the turns)."""
    n = end - first
    if n <= 1:
        return np.full(np.shape(k), first, np.int64) if np.ndim(k) else first
    period = 2 * (n - 1)
    k = np.asarray(k) % period
    out = first + np.where(k < n, k, period - k)
    return out.astype(np.int64) if out.ndim else int(out)


def ping_pong(t: int, first: int, end: int) -> np.ndarray:
    """Track indices [t] int64 for t frames looping [first, end) back and forth (loop_index)."""
    return loop_index(np.arange(t), first, end)


def ease_step(w: float, target: float) -> float:
    """One frame of the rest ease: REST_EASE of the way to target, snapped once within 0.02."""
    w += REST_EASE * (target - w)
    return target if abs(w - target) < 0.02 else w


def playback_tracks(bundle, t: int, pose_mode: str = "loop") -> tuple[np.ndarray, np.ndarray]:
    """Head poses [t, 4, 4] float64 and blink [t] float32 for t frames: "loop" plays the training
    tracks back and forth; "still" holds the reference pose with open eyes (blink 0)."""
    if pose_mode == "still":
        return np.repeat(bundle.reference_pose[None], t, 0), np.zeros(t, np.float32)
    if pose_mode != "loop":
        raise ValueError(f"pose mode must be 'loop' or 'still', got {pose_mode!r}")
    idx = ping_pong(t, *bundle.train_frames)
    return bundle.head_pose[idx].astype(np.float64), bundle.blink[idx].astype(np.float32)
