"""Renderer benchmark: the WGSL player against the torch renderer on the same scenes, in one run.

    .venv/bin/python benchmarks/render.py [--counts 10000 50000 100000] [--sizes 256 512]

Scenes: pdgs.scenes.synthetic_head(N) seen by head_camera(size), a dense head-and-shoulders with
hundreds of overlapping Gaussians per pixel. Prints two markdown tables: milliseconds per frame
(WGSL wall time including upload of the camera and the readback, its per-pass GPU times from
timestamp queries, torch forward on the CPU, and the ratio), then the torch renderer's
forward + backward, eager and torch.compile'd, the core of each training step.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from pdgs.scenes import head_camera, synthetic_head
from pdgs.trainer.render import cloud_tensors, render
from pdgs.trainer.render import rasterize as torch_raster


def _median_time(fn, repeat: int) -> float:
    fn()  # warm-up: pipelines, allocations
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def bench_render(counts, sizes, repeat: int) -> None:
    from pdgs.player.gpu.context import get_device
    from pdgs.player.gpu.renderer import GpuRenderer

    device = get_device()
    adapter = getattr(device, "adapter", None)
    name = adapter.info.get("device", "?") if adapter is not None else "?"
    threads = torch.get_num_threads()
    print(f"\n## Render, ms per frame (WGSL on {name}; torch on the CPU, {threads} threads)\n")
    gpu = GpuRenderer(timing=True)
    rows = []
    for n in counts:
        cloud = synthetic_head(n)
        gpu.set_scene(cloud)
        params = cloud_tensors(cloud)
        for size in sizes:
            cam = head_camera(size)
            wgsl = _median_time(lambda cam=cam: gpu.render(cam), repeat)
            passes = gpu.render(cam).timings_ms or {}
            with torch.no_grad():
                ref = _median_time(lambda cam=cam, params=params: render(**params, camera=cam),
                                   max(1, repeat // 2))
            pass_text = ", ".join(f"{k} {v:.1f}" for k, v in passes.items())
            rows.append((n, size, wgsl * 1e3, ref * 1e3, pass_text))
            print(f"  {n} Gaussians {size}px: wgsl {wgsl * 1e3:.1f} ms, torch {ref * 1e3:.1f} ms",
                  file=sys.stderr)
    print("| Gaussians | size | WGSL ms | torch CPU ms | torch / WGSL | WGSL passes (GPU ms) |")
    print("|---|---|---|---|---|---|")
    for n, size, w, t, p in rows:
        print(f"| {n} | {size} | {w:.1f} | {t:.1f} | {t / w:.2f}x | {p} |")


def bench_train_step(cases, repeat: int, compiled: bool) -> None:
    print(f"\n## Torch renderer forward + backward on the CPU ({torch.get_num_threads()} threads), seconds\n")
    modes = [False, True] if compiled else [False]
    results = {}
    for mode in modes:
        torch_raster.use_compiled_kernels(mode)
        for n, size in cases:
            params = {k: v.requires_grad_() for k, v in cloud_tensors(synthetic_head(n)).items()}
            cam = head_camera(size)

            def step(params=params, cam=cam):
                out = render(**params, camera=cam)
                out.image.sum().backward()

            if mode:
                for _ in range(3):  # compile, and recompile for the shapes dynamic=True specialises
                    step()
            results[(n, size, mode)] = _median_time(step, repeat)
            print(f"  {n} Gaussians {size}px compiled={mode}: {results[(n, size, mode)]:.3f} s",
                  file=sys.stderr)
    torch_raster.use_compiled_kernels(False)
    print("| Gaussians | size | eager s | compiled s |")
    print("|---|---|---|---|")
    for n, size in cases:
        comp = results.get((n, size, True))
        comp_text = "-" if comp is None else f"{comp:.3f}"
        print(f"| {n} | {size} | {results[(n, size, False)]:.3f} | {comp_text} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", type=int, nargs="+", default=[10_000, 50_000, 100_000])
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 512])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-render", action="store_true", help="only the training-step table")
    ap.add_argument("--skip-train", action="store_true", help="only the render table")
    ap.add_argument("--no-compile", action="store_true", help="skip the torch.compile column")
    args = ap.parse_args(argv)
    if not args.skip_render:
        bench_render(args.counts, args.sizes, args.repeat)
    if not args.skip_train:
        cases = [(20_000, 128), (50_000, 128), (20_000, 256), (50_000, 256)]
        bench_train_step(cases, args.repeat, not args.no_compile)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
