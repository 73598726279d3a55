"""Where played frames go: an mp4 with the speech muxed in (ffmpeg fed raw frames as they are
made), or a folder of PNGs; both atomic: a failed run leaves nothing behind."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pdgs.atomic import AtomicWriter
from pdgs.errors import PdgsError
from pdgs.mp4 import Mp4Writer
from pdgs.png import write_png


class Mp4Output(Mp4Writer):
    """H.264 video at `fps` plus the speech file's audio as AAC (exactly the frames written: one per
    40 ms of speech), streamed and renamed into place on close() (pdgs.mp4.Mp4Writer)."""

    def __init__(self, path: str | os.PathLike, width: int, height: int, fps: float, audio_path: str | os.PathLike):
        super().__init__(path, width, height, fps, audio_path)


class FramesOutput(AtomicWriter):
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
        path = self.path / f"frame_{self.frames:06d}.png"
        write_png(path, frame)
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
