"""The side-by-side review video: real | rendered | |difference| x4 per frame, streamed into ffmpeg
(imageio-ffmpeg's binary) as raw RGB, audio muxed in when given, renamed into place when complete."""

from __future__ import annotations

import contextlib
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import PdgsError

DIFF_GAIN = 4  # small errors are invisible at x1; x4 shows a 1/64 error as a visible 4/64 grey


def side_by_side(real: np.ndarray, rendered: np.ndarray) -> np.ndarray:
    """[H, W, 3] uint8 pair -> [H, 3W, 3] uint8: real | rendered | min(255, 4 |real - rendered|)."""
    a, b = np.asarray(real), np.asarray(rendered)
    if a.shape != b.shape or a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8 or b.dtype != np.uint8:
        raise ValueError(f"frames must be matching RGB uint8 [H, W, 3], got {a.dtype} {a.shape} and "
                         f"{b.dtype} {b.shape}")
    diff = np.minimum(np.abs(a.astype(np.int16) - b.astype(np.int16)) * DIFF_GAIN, 255).astype(np.uint8)
    return np.concatenate([a, b, diff], axis=1)


class SideBySideWriter:
    """`write(real, rendered)` per frame; `close()` finishes the mp4 (h264, yuv420p, AAC audio if an
    audio file was given, cut to the shorter of video and audio) and renames it to `path`. Used as a
    context manager, an exception leaves no file at `path`."""

    def __init__(self, path: str | os.PathLike, fps: float, audio_path: str | os.PathLike | None = None,
                 crf: int = 18):
        import imageio_ffmpeg

        self.path = Path(path)
        self.fps = float(fps)
        self.audio_path = Path(audio_path) if audio_path is not None else None
        if self.audio_path is not None and not self.audio_path.is_file():
            raise PdgsError(f"audio file not found: {self.audio_path}")
        self.crf = int(crf)
        self.frames = 0
        self._ffmpeg = imageio_ffmpeg.get_ffmpeg_exe()
        self._proc: subprocess.Popen | None = None
        self._stack = contextlib.ExitStack()
        self._tmp: Path | None = None
        self._log = None

    def _start(self, h: int, w: int) -> None:
        self._tmp = self._stack.enter_context(atomic_path(self.path, suffix=".mp4"))
        self._log = self._stack.enter_context(tempfile.TemporaryFile())
        cmd = [self._ffmpeg, "-y", "-loglevel", "error",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{self.fps:g}", "-i", "-"]
        if self.audio_path is not None:
            cmd += ["-i", str(self.audio_path), "-map", "0:v:0", "-map", "1:a:0", "-c:a", "aac",
                    "-b:a", "128k", "-shortest"]
        # yuv420p (what every player decodes) needs even sizes: pad odd ones by a pixel
        cmd += ["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-preset", "veryfast",
                "-crf", str(self.crf), "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4",
                str(self._tmp)]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log)
        self._shape = (h, w)

    def write(self, real: np.ndarray, rendered: np.ndarray) -> None:
        """One frame pair, RGB uint8 [H, W, 3] each (all frames the same size)."""
        frame = side_by_side(real, rendered)
        if self._proc is None:
            self._start(frame.shape[0], frame.shape[1])
        elif frame.shape[:2] != self._shape:
            raise ValueError(f"frame size changed from {self._shape} to {frame.shape[:2]}")
        try:
            self._proc.stdin.write(np.ascontiguousarray(frame).tobytes())
        except BrokenPipeError as e:
            raise PdgsError(f"ffmpeg stopped while writing {self.path}: {self._error()}") from e
        self.frames += 1

    def _error(self) -> str:
        if self._proc is not None:
            self._proc.wait()
        self._log.seek(0)
        lines = self._log.read().decode("utf-8", "replace").strip().splitlines()
        return lines[-1] if lines else f"exit code {self._proc.returncode if self._proc else '?'}"

    def close(self) -> None:
        if self._proc is None:
            raise PdgsError(f"no frames written to {self.path}")
        self._proc.stdin.close()
        if self._proc.wait() != 0:
            msg = self._error()
            self._abort()
            raise PdgsError(f"ffmpeg failed writing {self.path}: {msg}")
        self._stack.close()  # renames the finished file into place

    def _abort(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        # an exception through atomic_path removes the temporary file instead of renaming it
        with contextlib.suppress(RuntimeError):
            self._stack.__exit__(RuntimeError, RuntimeError("aborted"), None)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self._abort()


def side_by_side_writer(path: str | os.PathLike, fps: float, audio_path: str | os.PathLike | None = None
                        ) -> SideBySideWriter:
    """A SideBySideWriter for `path` (see there)."""
    return SideBySideWriter(path, fps, audio_path)
