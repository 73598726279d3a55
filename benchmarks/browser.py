"""Browser player benchmark: the page's render time per frame (deform + project + sort + rasterize +
composite + the readback to its canvas) in headless chromium on WebGPU, beside the Python player's
(deform + render + the numpy composite) on this machine's wgpu adapter, in the same run.

    .venv/bin/python -P benchmarks/browser.py [BUNDLE ...] [--scales 1 2] [--frames 40]

Per bundle and scale (the bundle's camera with its size and intrinsics times the scale, the plate
resized): `pdgs-play --web`'s page of tests/fixtures/speech/peter.flac opened with ?bench=N (N frames
drawn back to back, each timed from its motion to its pixels on the GPU and read back), then the same
N frames' motion through BundlePlayer.frame. Prints a markdown table, p50 / p95 ms per frame and the
ratio browser / Python. Chromium: /usr/bin/chromium with --enable-unsafe-webgpu (SwiftShader here).
"""

from __future__ import annotations

import argparse
import functools
import http.server
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SPEECH = REPO / "tests" / "fixtures" / "speech"


class Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


def python_times(bundle, folder: Path, scale: int, frames: int) -> tuple[np.ndarray, str]:
    import cv2

    from pdgs.player import motion_frames
    from pdgs.player.gpu.context import get_adapter
    from pdgs.player.play import BundlePlayer
    from pdgs.player.web_assets import scene_camera

    player = BundlePlayer(bundle)
    player.camera = scene_camera(bundle, scale)
    player.background = cv2.resize(bundle.background, (player.camera.width, player.camera.height),
                                   interpolation=cv2.INTER_LINEAR)
    data = (folder / "motion.bin").read_bytes()
    size = motion_frames.frame_bytes(bundle.num_vertices)
    count = len(data) // size
    player.warm()
    times = []
    for i in range(frames):
        f = motion_frames.decode(data[(i % count) * size:(i % count + 1) * size])
        t0 = time.perf_counter()
        player.frame(f.deform, f.pose, f.torso)
        times.append(1000 * (time.perf_counter() - t0))
    return np.array(times), get_adapter().info.get("device", "?")


def browser_times(driver, url: str, timeout: float = 900) -> tuple[np.ndarray, str]:
    driver.get(url)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        state = driver.execute_script("return document.body.dataset.state")
        if state == "ready":
            page = driver.execute_script("return window.pdgsPage")
            return np.array(page["bench"]["ms"]), (page["adapter"] or {}).get("architecture", "?")
        if state and state.startswith("error"):
            raise SystemExit(f"browser.py: the page failed: {state}")
        time.sleep(0.5)
    raise SystemExit(f"browser.py: the page did not finish in {timeout} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundles", nargs="*", default=[str(REPO / "exported_models" / n) for n in ("obama", "andrew")])
    ap.add_argument("--scales", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--frames", type=int, default=40)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO / "tests" / "web"))
    from conftest import chromium  # the tests' headless chromium with WebGPU

    from pdgs.player.bundle import load_bundle
    from pdgs.player.web_page import write_page

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        handler = functools.partial(Quiet, directory=tmp)
        httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=httpd.serve_forever, daemon=True).start()
        driver = chromium()
        try:
            for path in args.bundles:
                bundle = load_bundle(path)
                for scale in args.scales:
                    name = f"{Path(path).name}_{scale}"
                    write_page(path, SPEECH / "peter.flac", Path(tmp) / name, SPEECH / "peter.txt", scale=scale,
                               log=open("/dev/null", "w"))
                    url = f"http://127.0.0.1:{httpd.server_address[1]}/{name}/index.html?bench={args.frames}"
                    web, web_adapter = browser_times(driver, url)
                    py, py_adapter = python_times(bundle, Path(tmp) / name, scale, args.frames)
                    size = f"{bundle.camera.width * scale}"
                    rows.append((Path(path).name, size, web, py))
                    print(f"{name}: browser ({web_adapter}) p50 {np.median(web):.1f} ms, python ({py_adapter}) "
                          f"p50 {np.median(py):.1f} ms", file=sys.stderr, flush=True)
        finally:
            driver.quit()
            httpd.shutdown()
    print(f"\n{args.frames} frames each; browser: chromium {web_adapter} WebGPU; Python: wgpu on {py_adapter}\n")
    print("| avatar | size | browser p50 ms | browser p95 ms | Python p50 ms | Python p95 ms "
          "| browser / Python (p50) |")
    print("|---|---|---|---|---|---|---|")
    for name, size, web, py in rows:
        print(f"| {name} | {size} | {np.median(web):.1f} | {np.percentile(web, 95):.1f} | {np.median(py):.1f} | "
              f"{np.percentile(py, 95):.1f} | {np.median(web) / np.median(py):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
