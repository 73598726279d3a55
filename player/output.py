"""Where played frames go: an mp4 with the speech muxed in (ffmpeg fed raw frames as they are
made), or a folder of PNGs; both atomic: a failed run leaves nothing behind."""

from __future__ import annotations

import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from pdgs.errors import PdgsError

from .render_cli import png_bytes, to_rgb8


class Mp4Output:
    """H.264 video at `fps` plus the speech file's audio as AAC, written to a temporary name in the
    target folder and renamed on close(); abort() (or an exception in a `with`) removes it.

    Frames are piped to ffmpeg as they come (streaming: memory stays flat whatever the length)."""

    def __init__(self, path: str | os.PathLike, width: int, height: int, fps: float, audio_path: str | os.PathLike):
        import imageio_ffmpeg

        self.path = Path(path)
        self.width, self.height = width, height
        self.frames = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".mp4", dir=self.path.parent)
        os.close(fd)
        self._tmp = Path(tmp)
        self._log = tempfile.TemporaryFile()
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-hide_banner", "-loglevel", "error", "-nostdin",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{fps:g}", "-i", "-",
               "-i", str(audio_path), "-map", "0:v:0", "-map", "1:a:0",
               # yuv420p needs even sizes; pad rather than scale so that pixels stay pixels
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-preset", "veryfast", "-crf", "18",
               "-pix_fmt", "yuv420p", "-c:a", "aac", "-b:a", "128k", "-movflags", "+faststart",
               "-f", "mp4", str(self._tmp)]
        try:
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log)
        except OSError:
            self._cleanup()
            raise

    def write(self, frame: np.ndarray) -> None:
        """frame [H, W, 3] float in [0, 1] (or uint8)."""
        rgb8 = frame if frame.dtype == np.uint8 else to_rgb8(frame)
        if rgb8.shape != (self.height, self.width, 3):
            raise ValueError(f"frame must be [{self.height}, {self.width}, 3], got {rgb8.shape}")
        try:
            self._proc.stdin.write(rgb8.tobytes())
        except BrokenPipeError:
            self._proc.wait()
            raise PdgsError(f"ffmpeg stopped while writing {self.path}: {self._ffmpeg_message()}") from None
        self.frames += 1

    def _ffmpeg_message(self) -> str:
        self._log.seek(0)
        lines = self._log.read().decode("utf-8", "replace").strip().splitlines()
        return lines[-1] if lines else f"exit code {self._proc.returncode}"

    def close(self) -> Path:
        """Finish the file and move it into place."""
        try:
            self._proc.stdin.close()
        except BrokenPipeError:
            pass
        code = self._proc.wait()
        if code != 0:
            message = self._ffmpeg_message()
            self._cleanup()
            raise PdgsError(f"ffmpeg failed writing {self.path}: {message}")
        os.replace(self._tmp, self.path)
        self._log.close()
        return self.path

    def abort(self) -> None:
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait()
        self._cleanup()

    def _cleanup(self) -> None:
        self._tmp.unlink(missing_ok=True)
        self._log.close()

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is None:
            self.close()
        else:
            self.abort()


class FramesOutput:
    """frame_000000.png, ... in `folder`, each written atomically; abort() removes this run's frames
    (and the folder when this run created it)."""

    def __init__(self, folder: str | os.PathLike):
        self.path = Path(folder)
        if self.path.exists() and not self.path.is_dir():
            raise PdgsError(f"{self.path}: exists and is not a folder")
        self._created = not self.path.exists()
        self.path.mkdir(parents=True, exist_ok=True)
        self.frames = 0
        self._written: list[Path] = []

    def write(self, frame: np.ndarray) -> None:
        from pdgs.atomic import atomic_write_bytes

        rgb8 = frame if frame.dtype == np.uint8 else to_rgb8(frame)
        path = self.path / f"frame_{self.frames:06d}.png"
        atomic_write_bytes(path, png_bytes(rgb8))
        self._written.append(path)
        self.frames += 1

    def close(self) -> Path:
        return self.path

    def abort(self) -> None:
        for p in self._written:
            p.unlink(missing_ok=True)
        if self._created:
            try:
                self.path.rmdir()
            except OSError:  # someone else put files there meanwhile: leave them
                pass

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is None:
            self.close()
        else:
            self.abort()
