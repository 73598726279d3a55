"""Incremental audio features for live playback: 16 kHz samples in, in chunks of any size, and the
same [4, 81] rows per 40 ms frame as `compute_features` computes offline, as soon as the last
window of a frame is complete (120 samples, 7.5 ms, after the frame's end).

Frame t's rows are the windows starting at 640 t + 160 r - 120 (r = 0..3) over 400 samples, so the
frame is ready once 640 t + 760 samples are in; `flush()` ends the stream as the offline features end
(silence after the last sample, T = ceil(N / 640)). Memory: one window of history."""

from __future__ import annotations

import numpy as np

from pdgs.features.mel import HOP, N_CHANNELS, ROWS_PER_FRAME, WIN, window_rows

SAMPLES_PER_FRAME = HOP * ROWS_PER_FRAME  # 640
LEFT = WIN // 2 - HOP // 2  # 120: the first window starts this far before sample 0


class FeatureStream:
    """push(samples [n] float32) -> features [k, 4, 81] of the frames completed by them."""

    def __init__(self):
        self._buf = np.zeros(LEFT, np.float32)  # the silence before sample 0, then unread samples
        self._next_row = 0  # rows already emitted; _buf[0] is the sample at 160 * row - 120
        self.samples_in = 0
        self.frames_out = 0

    def ready_after(self, frame: int) -> int:
        """Samples that must have arrived for `frame` to come out of push()."""
        return SAMPLES_PER_FRAME * frame + (ROWS_PER_FRAME - 1) * HOP + WIN - LEFT

    def push(self, samples: np.ndarray) -> np.ndarray:
        x = np.asarray(samples, np.float32).reshape(-1)
        self.samples_in += x.size
        self._buf = np.concatenate([self._buf, x])
        # whole frames whose four windows lie inside the buffer
        n_frames = max(0, (self._buf.size - ((ROWS_PER_FRAME - 1) * HOP + WIN)) // SAMPLES_PER_FRAME + 1)
        return self._emit(n_frames)

    def flush(self) -> np.ndarray:
        """The last frames, silence after the last sample: the stream then holds ceil(N / 640)
        frames in all, as `compute_features` of the whole audio."""
        total = -(-self.samples_in // SAMPLES_PER_FRAME)
        missing = total - self.frames_out
        if missing <= 0:
            return np.zeros((0, ROWS_PER_FRAME, N_CHANNELS), np.float32)
        need = (missing - 1) * SAMPLES_PER_FRAME + (ROWS_PER_FRAME - 1) * HOP + WIN
        self._buf = np.concatenate([self._buf, np.zeros(max(0, need - self._buf.size), np.float32)])
        return self._emit(missing)

    def _emit(self, n_frames: int) -> np.ndarray:
        if n_frames == 0:
            return np.zeros((0, ROWS_PER_FRAME, N_CHANNELS), np.float32)
        n_rows = n_frames * ROWS_PER_FRAME
        windows = np.lib.stride_tricks.as_strided(
            self._buf, shape=(n_rows, WIN), strides=(self._buf.strides[0] * HOP, self._buf.strides[0]),
            writeable=False)
        rows = window_rows(windows)
        self._buf = self._buf[n_rows * HOP:].copy()
        self._next_row += n_rows
        self.frames_out += n_frames
        return rows.reshape(n_frames, ROWS_PER_FRAME, N_CHANNELS)
