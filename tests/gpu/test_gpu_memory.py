"""The player's per-frame GPU path keeps its memory flat: 1,000 frames (deform pre-pass, render,
timestamps, readback) grow the process's resident memory by less than 20 MB after a warm-up of
50 frames. Run in a child process so that nothing else this session loaded moves its RSS.

Before issue 14's fix, lavapipe recompiled the project shader at every dispatch (a uniform
steered its SH branches) and leaked ~0.4 MB a frame: 1,000 frames grew RSS by ~400 MB."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from pdgs.player.gpu.context import adapter_available

pytestmark = pytest.mark.skipif(not adapter_available(), reason="no wgpu adapter (install mesa-vulkan-drivers)")

WARMUP, FRAMES, LIMIT_MB = 50, 1000, 20.0

CHILD = r"""
import json, sys
import numpy as np
from pdgs.camera import Camera, look_at
from pdgs.gaussians import GaussianCloud
from pdgs.player.gpu.deform import GpuDeformer
from pdgs.player.gpu.renderer import GpuRenderer
from pdgs.player.posing import canonical_head_space

def rss_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0

warmup, frames = int(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(0)
n, v = 300, 20
means = rng.normal(0, 0.2, (n, 3))
quats = rng.normal(size=(n, 4))
group = rng.integers(0, 3, n).astype(np.uint8)
verts = rng.integers(0, v, (n, 3)).astype(np.int32)
weights = rng.dirichlet(np.ones(3), n).astype(np.float32) * (group == 2)[:, None]
# SH degree 3: every branch of the project shader runs.
cloud = GaussianCloud(means, np.full((n, 3), -3.0), quats, np.zeros(n), rng.normal(0, 0.3, (n, 16, 3)))
renderer = GpuRenderer(timing=True)
renderer.set_scene(cloud)
canon_means, canon_quats = canonical_head_space(cloud.means, cloud.quats, group, np.eye(4))
deformer = GpuDeformer(renderer, canon_means, canon_quats, group, verts, weights, v)
rss = {}
for t in range(warmup + frames):
    angle = 0.05 * t  # every frame a new camera, pose and deformation: new uniform values
    eye = (2.5 * np.sin(angle), 0.3, -2.5 * np.cos(angle))
    camera = Camera(48, 48, 50.0, 50.0, 24.0, 24.0, look_at(eye, (0.0, 0.0, 0.0)))
    pose = np.eye(4)
    pose[:3, 3] = (0.01 * np.sin(angle), 0.0, 0.0)
    deformer.set_frame(rng.normal(0, 0.01, (v, 3)).astype(np.float32), pose)
    image = renderer.render(camera).image
    if t + 1 == warmup:
        rss["warm"] = rss_mb()
rss["end"] = rss_mb()
rss["mean"] = float(image.mean())
print(json.dumps(rss))
"""


def test_a_thousand_frames_keep_rss_flat():
    proc = subprocess.run([sys.executable, "-c", CHILD, str(WARMUP), str(FRAMES)], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rss = json.loads(proc.stdout.strip().splitlines()[-1])
    assert rss["mean"] > 0.0  # the frames drew something
    growth = rss["end"] - rss["warm"]
    assert growth < LIMIT_MB, f"RSS grew {growth:.1f} MB over {FRAMES} frames ({rss})"
