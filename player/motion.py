"""Per-frame motion for playback: the bundle's ONNX motion generator on onnxruntime (CPU), run in
blocks with context so memory stays flat on long speech, and the looped pose and blink tracks."""

from __future__ import annotations

import os

import numpy as np

from pdgs.errors import FormatError
from pdgs.pauses import rest_blend, rest_weights
from pdgs.torso_motion import identity_track

BLOCK_FRAMES = 250  # 10 s of frames per onnxruntime call


class MotionModel:
    """motion.onnx: (audio [1, T, F], phonemes [1, T], blink [1, T]) -> (deform [1, T, V, 3], gate [1, T])."""

    def __init__(self, path: str | os.PathLike, receptive_field: int, threads: int | None = None,
                 history: int | None = None, lookahead: int | None = None,
                 rest_face: np.ndarray | None = None, rest_mask: np.ndarray | None = None,
                 blink_shape: np.ndarray | None = None, blink_mean: float = 0.0,
                 motion_gain: np.ndarray | None = None, motion_mean: np.ndarray | None = None,
                 silence_face: np.ndarray | None = None):
        """receptive_field: frames of context of the model, from the bundle's manifest (the export
        reads it off the model); never assumed here. history / lookahead: the past / future frames
        one output depends on (bundle.history / bundle.lookahead; default receptive_field // 2).
        rest_face [V, 3] / rest_mask [V]: how the face rests in pauses (pdgs.pauses; the bundle's
        tracks); None: the closed-lip neutral on every vertex. silence_face [V, 3]: the face held in
        pauses of a second or more (None: the rest face there too). blink_shape [V, 3]: the deformation per
        unit of blink, added to the model's times (blink_t - blink_mean) (None: the model's blinks alone).
        motion_gain [V] / motion_mean [V, 3]: the model's deformation D is shown as
        mean + gain x (D - mean), before the blink shape is added (the bundle's tracks: less of the
        upper face's motion than the model says, about the speaking mean; None: D whole)."""
        self.rest_face, self.rest_mask, self.silence_face = rest_face, rest_mask, silence_face
        self.motion_gain = None if motion_gain is None else np.asarray(motion_gain, np.float32)
        self.motion_mean = None if motion_mean is None else np.asarray(motion_mean, np.float32)
        self.blink_shape, self.blink_mean = blink_shape, np.float32(blink_mean)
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
        return cls(bundle.motion_path, bundle.receptive_field, threads, bundle.history, bundle.lookahead,
                   bundle.rest_face, bundle.rest_mask, bundle.blink_shape, bundle.blink_mean, bundle.motion_gain,
                   bundle.motion_mean, bundle.silence_face)

    def run(self, features: np.ndarray, tokens: np.ndarray, blink: np.ndarray,
            block: int = BLOCK_FRAMES, audio: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """features [T, 4, 81] (or [T, F]), tokens [T], blink [T] -> deform [T, V, 3], gate [T] float32:
        the model's deformation D as motion_mean + motion_gain x (D - motion_mean), plus
        (blink_t - blink_mean) x blink_shape.

        Blocks of `block` frames each see `history` frames more before and `lookahead` after and keep
        their centre, which equals one run over the whole sequence (the model is convolutional in time).
        audio [S] (16 kHz, the samples the features came from): the face rests in its pauses
        (`rest`), as the player shows it; None: the model's output as it is."""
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
        if self.motion_gain is not None:
            gain = self.motion_gain[:, None]
            centre = 0.0 if self.motion_mean is None else (1.0 - gain) * self.motion_mean
            deform = (gain * deform + centre).astype(np.float32)
        if self.blink_shape is not None:
            deform += (blink - self.blink_mean)[:, None, None] * self.blink_shape[None]
        if audio is not None:
            deform = self.rest(deform, *rest_weights(audio, t, tokens))
        return deform, np.concatenate(gates).astype(np.float32)

    def rest(self, deform: np.ndarray, move, hold, silence=0.0) -> np.ndarray:
        """deform [T, V, 3] (or [V, 3] with scalar weights) resting by the weights move / hold /
        silence (pdgs.pauses.rest_weights, or the live loop's) towards this model's rest face."""
        v = deform.shape[-2]
        face = np.zeros((v, 3), np.float32) if self.rest_face is None else self.rest_face
        mask = np.ones(v, np.float32) if self.rest_mask is None else self.rest_mask
        return rest_blend(deform, move, hold, face, mask, silence, self.silence_face)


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


def _playback_index(bundle, t: int, pose_mode: str) -> np.ndarray | None:
    """The track frames [t] that t frames of playback show: "loop" plays the training tracks back
    and forth; "still" (None) holds the reference."""
    if pose_mode == "still":
        return None
    if pose_mode != "loop":
        raise ValueError(f"pose mode must be 'loop' or 'still', got {pose_mode!r}")
    return ping_pong(t, *bundle.train_frames)


def playback_torso(bundle, t: int, pose_mode: str = "loop") -> np.ndarray:
    """The torso's motion [t, 3, 4] float32 on the frames playback_tracks gives: the tracks' torso_motion
    in the "loop" mode, zeros (the reference) in the "still" mode."""
    idx = _playback_index(bundle, t, pose_mode)
    return identity_track(t) if idx is None else bundle.torso_motion[idx]


def playback_tracks(bundle, t: int, pose_mode: str = "loop") -> tuple[np.ndarray, np.ndarray]:
    """Head poses [t, 4, 4] float64 and blink [t] float32 for t frames: "loop" plays the training
    tracks back and forth; "still" holds the reference pose with open eyes (blink 0)."""
    idx = _playback_index(bundle, t, pose_mode)
    if idx is None:
        return np.repeat(bundle.reference_pose[None], t, 0), np.zeros(t, np.float32)
    return bundle.head_pose[idx].astype(np.float64), bundle.blink[idx].astype(np.float32)
