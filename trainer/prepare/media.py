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
    rotation: int = 0  # display rotation in degrees (0, 90, 180, 270); width x height are upright


def _rotation(stream_text: str) -> int:
    """The display matrix's rotation (ffmpeg prints it as stream side data) or an old `rotate` tag,
    as a multiple of 90 degrees."""
    m = re.search(r"rotation of (-?[\d.]+) degrees", stream_text, re.IGNORECASE)
    if m is None:
        m = re.search(r"^\s*rotate\s*:\s*(-?[\d.]+)", stream_text, re.MULTILINE)
    return int(round(float(m.group(1)) / 90.0)) % 4 * 90 if m else 0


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
    # the video stream's own block (metadata, side data) runs until the next stream or the end
    block = re.split(r"\n\s*Stream #", text[video.start():], maxsplit=1)[0]
    rotation = _rotation(block)
    size = re.search(r"\b(\d{2,5})x(\d{2,5})\b", line)
    fps = re.search(r"([\d.]+) fps", line) or re.search(r"([\d.]+) tbr", line)
    dur = re.search(r"Duration: (\d+):(\d+):([\d.]+)", text)
    if size is None or fps is None:
        raise PdgsError(f"{path}: cannot read the video size or frame rate")
    duration = 0.0
    if dur is not None:
        duration = int(dur.group(1)) * 3600 + int(dur.group(2)) * 60 + float(dur.group(3))
    w, h = int(size.group(1)), int(size.group(2))
    if rotation in (90, 270):  # ffmpeg rotates while decoding (autorotate): report what it yields
        w, h = h, w
    return VideoInfo(w, h, float(fps.group(1)), duration,
                     re.search(r"Stream #\S+.*?: Audio: ", text) is not None, rotation)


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


def crop_filter(crop: tuple[int, int, int], size: int, frame: tuple[int, int] | None = None) -> str:
    """ffmpeg filters for the square crop (x0, y0, side), edge-replicated where it leaves the
    frame (width, height), scaled to size x size."""
    x0, y0, side = crop
    flags = "area" if side >= size else "bicubic"
    scale = f"scale={size}:{size}:flags={flags}"
    if frame is None:
        return f"crop={side}:{side}:{x0}:{y0},{scale}"
    w, h = frame
    l, t = max(0, -x0), max(0, -y0)
    r, b = max(0, x0 + side - w), max(0, y0 + side - h)
    if l + r >= side or t + b >= side:
        raise PdgsError(f"crop {crop} does not overlap the {w}x{h} frame")
    vf = f"crop={side - l - r}:{side - t - b}:{x0 + l}:{y0 + t}"
    if l or t or r or b:
        vf += (f",pad={side}:{side}:{l}:{t},"
               f"fillborders=left={l}:right={r}:top={t}:bottom={b}:mode=smear")
    return f"{vf},{scale}"


def sample_frames(path: Path, info: VideoInfo, rate: str, long_side: int,
                  max_seconds: float | None = None) -> Iterator[tuple[np.ndarray, float]]:
    """Yield (rgb [h, w, 3] uint8, scale) for frames at `rate` per second (an ffmpeg rate such as
    "25/12"), upright, downscaled so the long side is at most long_side; scale = sampled / source."""
    k = min(1.0, long_side / max(info.width, info.height))
    w, h = max(2, int(info.width * k) // 2 * 2), max(2, int(info.height * k) // 2 * 2)
    cmd = [ffmpeg_exe(), "-nostdin", "-v", "error", "-i", str(path)]
    if max_seconds is not None:
        cmd += ["-t", f"{max_seconds:.3f}"]
    cmd += ["-an", "-vf", f"fps={rate},scale={w}:{h}:flags=area", "-pix_fmt", "rgb24", "-f", "rawvideo", "-"]
    yield from ((f, w / info.width) for f in _read_raw(cmd, path, w, h))


def _read_raw(cmd: list[str], path: Path, w: int, h: int) -> Iterator[np.ndarray]:
    nbytes = w * h * 3
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        try:
            while True:
                buf = proc.stdout.read(nbytes)
                if len(buf) < nbytes:
                    break
                yield np.frombuffer(buf, np.uint8).reshape(h, w, 3)
        finally:
            proc.stdout.close()
            err = proc.stderr.read().decode("utf-8", "replace").strip()
            rc = proc.wait()
    if rc != 0:
        raise PdgsError(f"{path}: video decoding failed ({err.splitlines()[-1] if err else rc})")


def stream_frames(path: Path, size: int, crop: tuple[int, int, int], fps: float = FPS,
                  max_seconds: float | None = None, frame: tuple[int, int] | None = None
                  ) -> Iterator[np.ndarray]:
    """Yield [size, size, 3] uint8 RGB frames resampled to `fps` by their timestamps (variable
    frame rate too), upright, cropped to the square crop = (x0, y0, side) in upright source pixels
    and resized (area filtering down, bicubic up). A crop reaching past the frame (then `frame`,
    the upright (width, height), is needed) is filled by repeating the frame's edge."""
    vf = f"fps={fps}," + crop_filter(crop, size, frame)
    cmd = [ffmpeg_exe(), "-nostdin", "-v", "error", "-i", str(path)]
    if max_seconds is not None:
        cmd += ["-t", f"{max_seconds:.3f}"]
    cmd += ["-an", "-vf", vf, "-pix_fmt", "rgb24", "-f", "rawvideo", "-"]
    yield from _read_raw(cmd, path, size, size)
