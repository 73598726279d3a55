"""Audio loading for everything that reads speech: any file in, 16 kHz (or `sr`) float32 mono out."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np

from pdgs.errors import PdgsError
from pdgs.timebase import SAMPLE_RATE


def ffmpeg_exe() -> str:
    """The static ffmpeg that imageio-ffmpeg ships (no system ffmpeg needed)."""
    try:
        import imageio_ffmpeg
    except ImportError:  # pragma: no cover - a dependency of the package
        raise PdgsError("imageio-ffmpeg is not installed (it provides ffmpeg)") from None
    return imageio_ffmpeg.get_ffmpeg_exe()


def _read_soundfile(path: Path) -> tuple[np.ndarray, int] | None:
    try:
        import soundfile
        data, rate = soundfile.read(str(path), dtype="float32", always_2d=True)
    except (ImportError, RuntimeError, OSError, TypeError, ValueError):
        return None  # not a format libsndfile knows (mp4, m4a, ...): ffmpeg below
    return data.mean(axis=1).astype(np.float32), int(rate)


def _read_ffmpeg(path: Path, sr: int) -> np.ndarray:
    # first_pts=0: audio that starts after the container's start (a video whose audio stream begins
    # late) is padded with silence at the front, so sample 0 is the first video frame's time
    cmd = [ffmpeg_exe(), "-nostdin", "-v", "error", "-i", str(path), "-vn", "-ac", "1", "-af", "aresample=first_pts=0",
           "-ar", str(sr), "-f", "f32le", "-"]
    try:
        proc = subprocess.run(cmd, check=True, capture_output=True)
    except subprocess.CalledProcessError as exc:
        msg = exc.stderr.decode("utf-8", "replace").strip().splitlines()
        raise PdgsError(f"{path}: cannot decode audio ({msg[-1] if msg else 'ffmpeg failed'})") from None
    return np.frombuffer(proc.stdout, dtype="<f4").astype(np.float32)


def resample(audio: np.ndarray, src_sr: int, dst_sr: int) -> np.ndarray:
    """Band-limited resampling by ffmpeg's swresample (same filter as decoding other rates)."""
    if src_sr == dst_sr:
        return np.asarray(audio, np.float32)
    cmd = [ffmpeg_exe(), "-nostdin", "-v", "error", "-f", "f32le", "-ar", str(src_sr), "-ac", "1", "-i", "-",
           "-ar", str(dst_sr), "-f", "f32le", "-"]
    out = subprocess.run(cmd, check=True, capture_output=True,
                         input=np.ascontiguousarray(audio, "<f4").tobytes()).stdout
    return np.frombuffer(out, dtype="<f4").astype(np.float32)


def load_audio(path: str | os.PathLike, sr: int = SAMPLE_RATE) -> np.ndarray:
    """Read WAV/FLAC (any rate, mono or stereo) or the audio track of any container.

    Returns float32 mono samples in [-1, 1] at `sr` Hz, shape [N]. Raises PdgsError on a missing,
    unreadable or empty file (and on a file without an audio stream)."""
    path = Path(path)
    if not path.is_file():
        raise PdgsError(f"{path}: audio file not found")
    if path.stat().st_size == 0:
        raise PdgsError(f"{path}: audio file is empty")
    got = _read_soundfile(path)
    if got is not None:
        audio, rate = got
        audio = resample(audio, rate, sr)
    else:
        audio = _read_ffmpeg(path, sr)
    if audio.size == 0:
        raise PdgsError(f"{path}: no audio samples (no audio stream, or an empty one)")
    if not np.all(np.isfinite(audio)):
        raise PdgsError(f"{path}: audio has non-finite samples")
    return audio


def write_wav16(path: str | os.PathLike, audio: np.ndarray, sr: int = SAMPLE_RATE) -> None:
    """Write float audio as 16-bit PCM WAV, atomically."""
    import soundfile

    from pdgs.atomic import atomic_path
    with atomic_path(path, suffix=".wav") as tmp:
        soundfile.write(str(tmp), np.clip(audio, -1.0, 1.0), sr, subtype="PCM_16", format="WAV")
