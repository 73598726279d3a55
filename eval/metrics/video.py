"""The side-by-side review video: real | rendered | |difference| x4 per frame, streamed into ffmpeg
(imageio-ffmpeg's binary) as raw RGB, audio muxed in when given, renamed into place when complete."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pdgs.atomic import AtomicWriter
from pdgs.errors import PdgsError
from pdgs.mp4 import Mp4Writer

DIFF_GAIN = 4  # small errors are invisible at x1; x4 shows a 1/64 error as a visible 4/64 grey


def side_by_side(real: np.ndarray, rendered: np.ndarray) -> np.ndarray:
    """[H, W, 3] uint8 pair -> [H, 3W, 3] uint8: real | rendered | min(255, 4 |real - rendered|)."""
    a, b = np.asarray(real), np.asarray(rendered)
    if a.shape != b.shape or a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8 or b.dtype != np.uint8:
        raise ValueError(f"frames must be matching RGB uint8 [H, W, 3], got {a.dtype} {a.shape} and "
                         f"{b.dtype} {b.shape}")
    diff = np.minimum(np.abs(a.astype(np.int16) - b.astype(np.int16)) * DIFF_GAIN, 255).astype(np.uint8)
    return np.concatenate([a, b, diff], axis=1)


class SideBySideWriter(AtomicWriter):
    """`write(real, rendered)` per frame; `close()` finishes the mp4 (h264, yuv420p, AAC audio if an
    audio file was given, cut to the shorter of video and audio) and renames it to `path`. Used as a
    context manager, an exception leaves no file at `path`. The frame size comes from the first pair."""

    def __init__(self, path: str | os.PathLike, fps: float, audio_path: str | os.PathLike | None = None,
                 crf: int = 18):
        self.path = Path(path)
        self.fps = float(fps)
        self.audio_path = Path(audio_path) if audio_path is not None else None
        if self.audio_path is not None and not self.audio_path.is_file():
            raise PdgsError(f"audio file not found: {self.audio_path}")
        self.crf = int(crf)
        self._video: Mp4Writer | None = None

    @property
    def frames(self) -> int:
        return 0 if self._video is None else self._video.frames

    def write(self, real: np.ndarray, rendered: np.ndarray) -> None:
        """One frame pair, RGB uint8 [H, W, 3] each (all frames the same size)."""
        frame = side_by_side(real, rendered)
        if self._video is None:
            self._video = Mp4Writer(self.path, frame.shape[1], frame.shape[0], self.fps, self.audio_path,
                                    shortest=True, crf=self.crf)
        elif frame.shape[:2] != (self._video.height, self._video.width):
            raise ValueError(f"frame size changed from {(self._video.height, self._video.width)} to "
                             f"{frame.shape[:2]}")
        self._video.write(frame)

    def close(self) -> None:
        if self._video is None:
            raise PdgsError(f"no frames written to {self.path}")
        self._video.close()

    def abort(self) -> None:
        if self._video is not None:
            self._video.abort()


def side_by_side_writer(path: str | os.PathLike, fps: float, audio_path: str | os.PathLike | None = None
                        ) -> SideBySideWriter:
    """A SideBySideWriter for `path` (see there)."""
    return SideBySideWriter(path, fps, audio_path)
