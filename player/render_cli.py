"""`pdgs-play SCENE.ply`: headless rendering of a 3DGS PLY with the WGSL renderer, to one PNG
from a camera file or to a turntable (a folder of PNGs or an .mp4)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from pdgs.errors import PdgsError, exit_code_of
from pdgs.png import write_png
from pdgs.timebase import FPS

ORBIT_FPS = FPS  # turntables play at the shared frame rate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="3DGS PLY file to render")
    parser.add_argument("--camera", help="camera JSON (docs/camera-format.md); required without --orbit")
    parser.add_argument("--out", required=True,
                        help="output: FRAME.png, or with --orbit a folder of PNGs or a .mp4 file")
    parser.add_argument("--orbit", type=int, metavar="N",
                        help="render a turntable of N frames around the scene's robust centre")
    parser.add_argument("--size", default="512x512", metavar="WxH",
                        help="turntable frame size when no --camera is given (default 512x512)")
    parser.add_argument("--background", metavar="R,G,B",
                        help="background colour in [0, 1], e.g. 1,1,1 (default: the camera's, else black)")
    parser.add_argument("--profile", action="store_true", help="print per-pass GPU times (ms) on stderr")


def _parse_background(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise PdgsError(f"--background expects three numbers r,g,b, got {text!r}")
    return values


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise PdgsError(f"--size expects WxH, e.g. 512x512, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise PdgsError(f"--size must be positive, got {text!r}")
    return w, h


def robust_center_and_radius(means: np.ndarray) -> tuple[np.ndarray, float]:
    """Median centre of the Gaussians [N, 3] and the 95th-percentile distance from it (outliers
    and stray floaters do not move the turntable)."""
    finite = means[np.all(np.isfinite(means), axis=1)]
    if len(finite) == 0:
        return np.zeros(3), 1.0
    center = np.median(finite, axis=0)
    extent = float(np.percentile(np.linalg.norm(finite - center, axis=1), 95))
    return center, max(extent, 1e-3)


def orbit_views(cloud, count: int, camera, size: tuple[int, int], background) -> list:
    from pdgs.camera import orbit_cameras

    center, extent = robust_center_and_radius(cloud.means)
    if camera is not None:
        width, height = camera.width, camera.height
        fov = 2 * math.degrees(math.atan(camera.width / (2 * camera.fx)))
    else:
        (width, height), fov = size, 40.0
    # Far enough that the robust extent fills about 80% of the narrower half-field of view.
    half = math.radians(fov) / 2 * min(1.0, height / width)
    distance = extent / math.sin(half) / 0.8 if half > 0 else 3 * extent
    return orbit_cameras(center, distance, count, width, height, fov_deg=fov, background=background)


def _print_profile(timings: list[dict[str, float]]) -> None:
    names = [k for k in timings[0] if k != "total"] + ["total"]
    print("pass          ms", file=sys.stderr)
    for name in names:
        print(f"{name:<12} {np.mean([t[name] for t in timings]):8.2f}", file=sys.stderr)


def _write_mp4(path: Path, frames, width: int, height: int) -> None:
    from pdgs.mp4 import Mp4Writer

    with Mp4Writer(path, width, height, ORBIT_FPS) as video:
        for frame in frames:
            video.write(frame)


def run(args: argparse.Namespace) -> int:
    """Render as the parsed arguments say; 0 on success, 2 with one line on stderr on failure."""
    return exit_code_of("pdgs-play", _run, args)


def _run(args: argparse.Namespace) -> None:
    from pdgs.camera import Camera, load_camera
    from pdgs.player.gpu.renderer import GpuRenderer
    from pdgs.ply import read_ply

    if args.orbit is None and not args.camera:
        raise PdgsError("give --camera CAMERA.json, or --orbit N for a turntable")
    if args.orbit is not None and args.orbit <= 0:
        raise PdgsError(f"--orbit expects a positive frame count, got {args.orbit}")
    cloud = read_ply(args.scene)
    camera = load_camera(args.camera) if args.camera else None
    background = _parse_background(args.background) if args.background else None
    if camera is not None and background is not None:
        d = camera.to_dict()
        d["background"] = background
        camera = Camera.from_dict(d)
    renderer = GpuRenderer(timing=args.profile)
    renderer.set_scene(cloud)
    timings: list[dict[str, float]] = []

    def frame(cam) -> np.ndarray:
        result = renderer.render(cam)
        if result.timings_ms:
            timings.append(result.timings_ms)
        return result.image

    out = Path(args.out)
    if args.orbit is None:
        write_png(out, frame(camera))
    else:
        bg = background or (camera.background if camera is not None else (0.0, 0.0, 0.0))
        views = orbit_views(cloud, args.orbit, camera, _parse_size(args.size), bg)
        if out.suffix.lower() == ".mp4":
            _write_mp4(out, (frame(v) for v in views), views[0].width, views[0].height)
        else:
            out.mkdir(parents=True, exist_ok=True)
            for i, view in enumerate(views):
                write_png(out / f"frame_{i:04d}.png", frame(view))
    if args.profile:
        if timings:
            _print_profile(timings)
        else:
            print("pdgs-play: this adapter has no timestamp queries; no profile", file=sys.stderr)
    print(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="pdgs-play", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))
