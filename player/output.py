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


class LiveMp4Output(AtomicWriter):
    """Live playback's mp4: write(frame, samples) with each frame's own 640 samples (what was fed:
    speech or inserted silence); the video streams into ffmpeg, the samples into a WAV beside it, and
    close() muxes both into `path` (atomically: nothing there until it is complete)."""

    def __init__(self, path: str | os.PathLike, width: int, height: int, fps: float):
        import soundfile

        from pdgs.atomic import remove_leftovers, temporary_file_beside
        from pdgs.timebase import SAMPLE_RATE

        self.path = Path(path)
        self.frames = 0
        remove_leftovers(self.path.parent, [self.path.name])  # a killed live run's video and audio
        self._video = Mp4Writer(temporary_file_beside(self.path, ".vmp4"), width, height, fps)
        self._wav_path = temporary_file_beside(self.path, ".wav")
        self._wav = soundfile.SoundFile(str(self._wav_path), "w", SAMPLE_RATE, 1, "PCM_16", format="WAV")

    def write(self, frame: np.ndarray, samples: np.ndarray | None = None) -> None:
        self._video.write(frame)
        if samples is not None:
            self._wav.write(np.clip(np.asarray(samples, np.float32), -1.0, 1.0))
        self.frames += 1

    def close(self) -> Path:
        from pdgs.mp4 import remux_with_audio

        try:
            self._wav.close()
            video = self._video.close()
            remux_with_audio(video, self._wav_path, self.path)
        finally:
            self._cleanup()
        return self.path

    def abort(self) -> None:
        self._video.abort()
        self._cleanup()

    def _cleanup(self) -> None:
        if not self._wav.closed:
            self._wav.close()
        self._wav_path.unlink(missing_ok=True)
        self._video.path.unlink(missing_ok=True)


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

    def write(self, frame: np.ndarray, samples: np.ndarray | None = None) -> None:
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
