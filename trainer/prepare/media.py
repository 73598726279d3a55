"""Video probing and streamed decoding through ffmpeg pipes: never more than one frame in memory."""

from __future__ import annotations

import re
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdgs.errors import PdgsError
from pdgs.features.audio import ffmpeg_exe
from pdgs.timebase import FPS


@dataclass(frozen=True)
class VideoInfo:
    width: int
    height: int
    fps: float
    duration: float  # seconds (container)
    has_audio: bool


def probe(path: Path) -> VideoInfo:
    """Read the stream header that `ffmpeg -i` prints; PdgsError when it is not a readable video."""
    path = Path(path)
    if not path.is_file():
        raise PdgsError(f"{path}: video file not found")
    proc = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(path)],
                          capture_output=True, text=True, errors="replace")
    text = proc.stderr
    video = re.search(r"Stream #\S+.*?: Video: .*", text)
    if video is None:
        last = text.strip().splitlines()[-1] if text.strip() else "no output"
        raise PdgsError(f"{path}: not a readable video ({last})")
    line = video.group(0)
    size = re.search(r"\b(\d{2,5})x(\d{2,5})\b", line)
    fps = re.search(r"([\d.]+) fps", line) or re.search(r"([\d.]+) tbr", line)
    dur = re.search(r"Duration: (\d+):(\d+):([\d.]+)", text)
    if size is None or fps is None:
        raise PdgsError(f"{path}: cannot read the video size or frame rate")
    duration = 0.0
    if dur is not None:
        duration = int(dur.group(1)) * 3600 + int(dur.group(2)) * 60 + float(dur.group(3))
    return VideoInfo(int(size.group(1)), int(size.group(2)), float(fps.group(1)), duration,
                     re.search(r"Stream #\S+.*?: Audio: ", text) is not None)


def grab_frame(path: Path, t: float, max_side: int = 640) -> np.ndarray | None:
    """One RGB frame near time t (for choosing the crop), downscaled to at most max_side."""
    cmd = [ffmpeg_exe(), "-nostdin", "-v", "error", "-ss", f"{t:.3f}", "-i", str(path), "-frames:v", "1",
           "-vf", f"scale='min({max_side},iw)':-2", "-f", "image2pipe", "-vcodec", "png", "-"]
    proc = subprocess.run(cmd, capture_output=True)
    if proc.returncode != 0 or not proc.stdout:
        return None
    import cv2
    img = cv2.imdecode(np.frombuffer(proc.stdout, np.uint8), cv2.IMREAD_COLOR)
    return None if img is None else img[:, :, ::-1].copy()


def stream_frames(path: Path, size: int, crop: tuple[int, int, int], fps: float = FPS,
                  max_seconds: float | None = None) -> Iterator[np.ndarray]:
    """Yield [size, size, 3] uint8 RGB frames resampled to `fps`, cropped to the square
    crop = (x0, y0, side) in source pixels and resized with area filtering."""
    x0, y0, side = crop
    vf = f"fps={fps},crop={side}:{side}:{x0}:{y0},scale={size}:{size}:flags=area"
    cmd = [ffmpeg_exe(), "-nostdin", "-v", "error", "-i", str(path)]
    if max_seconds is not None:
        cmd += ["-t", f"{max_seconds:.3f}"]
    cmd += ["-an", "-vf", vf, "-pix_fmt", "rgb24", "-f", "rawvideo", "-"]
    nbytes = size * size * 3
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        try:
            while True:
                buf = proc.stdout.read(nbytes)
                if len(buf) < nbytes:
                    break
                yield np.frombuffer(buf, np.uint8).reshape(size, size, 3)
        finally:
            proc.stdout.close()
            err = proc.stderr.read().decode("utf-8", "replace").strip()
            rc = proc.wait()
    if rc != 0:
        raise PdgsError(f"{path}: video decoding failed ({err.splitlines()[-1] if err else rc})")
