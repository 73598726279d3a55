"""Player benchmark: end-to-end frames per second of `pdgs-play BUNDLE --audio` and the time per
stage, at the bundle's size and at a larger synthetic camera, on the present adapter.

    .venv/bin/python benchmarks/play.py BUNDLE [--audio SPEECH] [--transcript TXT] [--scales 1 2] [--frames 50]

Per scale: the bundle's camera with fx, fy, cx, cy and size multiplied (the same avatar seen
sharper; the plate upscaled), speech -> features, phonemes, ONNX motion, then `--frames` frames of
deform + render (one submit) + composite + H.264 encode. Beside it, the same frames rendered
without the deform pre-pass (the static PLY): the ratio is the deform stage's end-to-end cost.
Prints a markdown table (milliseconds per frame; GPU stages from timestamp queries).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pdgs.timebase import FPS

DEFAULT_AUDIO = Path(__file__).resolve().parents[2] / "shared" / "data" / "speech" / "lj001_0002.flac"


def scaled(bundle, scale: int):
    import cv2

    from pdgs.camera import Camera

    if scale == 1:
        return bundle
    c = bundle.camera
    cam = Camera(c.width * scale, c.height * scale, c.fx * scale, c.fy * scale, (c.cx + 0.5) * scale - 0.5,
                 (c.cy + 0.5) * scale - 0.5)
    plate = cv2.resize(bundle.background, (cam.width, cam.height), interpolation=cv2.INTER_LINEAR)
    return dataclasses.replace(bundle, camera=cam, background=plate)


def bench(bundle, speech, frames: int) -> dict:
    from pdgs.player.motion import MotionModel, playback_torso, playback_tracks
    from pdgs.player.output import Mp4Output
    from pdgs.player.play import BundlePlayer

    out: dict[str, float] = {}
    t0 = time.perf_counter()
    poses, blink = playback_tracks(bundle, speech.num_frames)
    torso = playback_torso(bundle, speech.num_frames)
    deform, _ = MotionModel.of(bundle).run(speech.features, speech.tokens, blink)
    out["motion, whole speech (ms total)"] = 1000 * (time.perf_counter() - t0)
    player = BundlePlayer(bundle, timing=True)
    n = min(frames, speech.num_frames)
    player.frame(deform[0], poses[0], torso[0])  # warm-up: pipelines, buffer growth
    player.gpu_ms.clear()
    wall = {"render": 0.0, "composite": 0.0, "encode": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        sink = Mp4Output(Path(tmp) / "bench.mp4", bundle.camera.width, bundle.camera.height, FPS, speech.path)
        start = time.perf_counter()
        for t in range(n):
            a = time.perf_counter()
            result = player.render(deform[t], poses[t], torso[t])
            b = time.perf_counter()
            frame = player.composite(result)
            c = time.perf_counter()
            sink.write(frame)
            wall["render"] += b - a
            wall["composite"] += c - b
            wall["encode"] += time.perf_counter() - c
        loop = time.perf_counter() - start
        sink.abort()
    out.update({k: 1000 * v / n for k, v in wall.items()})
    out.update({f"gpu {k}": float(np.mean(v)) for k, v in player.gpu_ms.items()})
    out["frame loop fps"] = n / loop
    # Baseline: the renderer alone on the static PLY (no deform pass), same camera and frames.
    from pdgs.player.gpu.renderer import GpuRenderer

    r = GpuRenderer(player.renderer.device)
    r.set_scene(bundle.cloud)
    r.render(bundle.camera)
    start = time.perf_counter()
    for _ in range(n):
        r.render(bundle.camera)
    out["static render fps"] = n / (time.perf_counter() - start)
    out["stats"] = player.renderer.last_stats
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundle")
    ap.add_argument("--audio", default=str(DEFAULT_AUDIO))
    ap.add_argument("--transcript", help="default: the audio's .txt beside it, if any")
    ap.add_argument("--scales", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--frames", type=int, default=50)
    args = ap.parse_args(argv)
    from pdgs.player.bundle import load_bundle
    from pdgs.player.gpu.context import get_adapter
    from pdgs.player.speech import prepare_speech

    transcript = args.transcript or (Path(args.audio).with_suffix(".txt") if Path(args.audio).with_suffix(".txt")
                                     .is_file() else None)
    bundle = load_bundle(args.bundle)
    speech = prepare_speech(args.audio, transcript)
    info = get_adapter().info
    print(f"adapter: {info.get('device', '?')} ({info.get('backend_type', '?')}); bundle {bundle.root.name}: "
          f"{len(bundle.cloud)} Gaussians; speech {speech.duration_s:.2f} s = {speech.num_frames} frames; "
          f"features {1000 * speech.timings_s['features']:.0f} ms, phonemes {1000 * speech.timings_s['phonemes']:.0f} "
          f"ms (once per speech)", file=sys.stderr)
    results = {}
    for s in args.scales:
        b = scaled(bundle, s)
        results[f"{b.camera.width}x{b.camera.height}"] = bench(b, speech, args.frames)
    cols = list(results)
    keys = [k for k in next(iter(results.values())) if k != "stats"]
    print("| stage (ms per frame) | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for k in keys:
        print(f"| {k} | " + " | ".join(f"{results[c][k]:.2f}" for c in cols) + " |")
    print("| deform overhead (static / frame-loop fps, incl. composite+encode) | "
          + " | ".join(f"{results[c]['static render fps'] / results[c]['frame loop fps']:.2f}x" for c in cols) + " |")
    print("| visible / intersections | " + " | ".join(
        f"{results[c]['stats'].num_visible} / {results[c]['stats'].num_intersections}" for c in cols) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
