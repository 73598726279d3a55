"""H.264 mp4 files from frames as they are made: raw RGB piped into ffmpeg (imageio-ffmpeg's
binary), an audio file muxed in when given, written under a temporary name beside the target and
renamed on close(), so a failed or aborted run leaves nothing at the target."""

from __future__ import annotations

import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from pdgs.atomic import AtomicWriter, remove_leftovers, temporary_file_beside
from pdgs.errors import PdgsError
from pdgs.lifetime import child_preexec
from pdgs.pixels import to_rgb8


class Mp4Writer(AtomicWriter):
    """`write(frame)` per frame ([H, W, 3] float in [0, 1] or uint8), then `close()`; `abort()` (or
    an exception inside a `with`) removes the partial file. Memory stays flat whatever the length.

    audio_path: muxed as AAC; shortest: cut the file to the shorter of video and audio."""

    def __init__(self, path: str | os.PathLike, width: int, height: int, fps: float,
                 audio_path: str | os.PathLike | None = None, shortest: bool = False, crf: int = 18):
        import imageio_ffmpeg

        self.path = Path(path)
        self.width, self.height = width, height
        self.frames = 0
        if audio_path is not None and not Path(audio_path).is_file():
            raise PdgsError(f"audio file not found: {audio_path}")
        remove_leftovers(self.path.parent, [self.path.name])  # a killed run's .partial for this target
        # the user's ordinary permissions, not 0600; not named .mp4: a killed run's file is no video
        self._tmp = temporary_file_beside(self.path, ".partial")
        self._log = tempfile.TemporaryFile()
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-hide_banner", "-loglevel", "error", "-nostdin",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{fps:g}", "-i", "-"]
        if audio_path is not None:
            cmd += ["-i", str(audio_path), "-map", "0:v:0", "-map", "1:a:0", "-c:a", "aac", "-b:a", "128k"]
            cmd += ["-shortest"] if shortest else []
        # yuv420p (what every player decodes) needs even sizes; pad rather than scale so pixels stay pixels
        cmd += ["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-preset", "veryfast",
                "-crf", str(int(crf)), "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4",
                str(self._tmp)]
        try:
            # ffmpeg dies with this process: killed, it must not finish the file from what it got
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log,
                                          preexec_fn=child_preexec())
        except OSError:
            self._cleanup()
            raise

    def write(self, frame: np.ndarray) -> None:
        rgb8 = to_rgb8(frame)
        if rgb8.shape != (self.height, self.width, 3):
            raise ValueError(f"frame must be [{self.height}, {self.width}, 3], got {rgb8.shape}")
        try:
            self._proc.stdin.write(np.ascontiguousarray(rgb8).tobytes())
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


def remux_with_audio(video: str | os.PathLike, audio: str | os.PathLike, path: str | os.PathLike) -> Path:
    """`path` := the video stream of `video` (copied) with `audio` as AAC, through a temporary file
    renamed into place."""
    import imageio_ffmpeg

    path = Path(path)
    tmp = temporary_file_beside(path, ".partial")
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-hide_banner", "-loglevel", "error", "-nostdin", "-i", str(video),
           "-i", str(audio), "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy", "-c:a", "aac", "-b:a", "128k",
           "-movflags", "+faststart", "-f", "mp4", str(tmp)]
    try:
        proc = subprocess.run(cmd, capture_output=True, preexec_fn=child_preexec())
        if proc.returncode != 0:
            msg = proc.stderr.decode("utf-8", "replace").strip().splitlines()
            raise PdgsError(f"ffmpeg failed writing {path}: {msg[-1] if msg else proc.returncode}")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
