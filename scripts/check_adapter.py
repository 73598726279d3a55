"""CI's GPU check, run by test.sh before pytest so that "passed" never means "every GPU test
skipped": the player's adapter (wgpu request_adapter_sync, as pdgs.player.gpu.context gets it)
must exist and be the one expected.

PDGS_EXPECT_ADAPTER says which:
  lavapipe   Mesa's CPU Vulkan driver (llvmpipe on the Vulkan backend); the default on a machine
             without a GPU device
  gpu        any hardware adapter (not a CPU one); the default where /dev/dri/renderD*, /dev/nvidia0
             or /dev/dxg exists
  any        whatever adapter there is, as long as there is one
  TEXT       an adapter whose vendor, device or description contains TEXT (case-insensitive),
             e.g. PDGS_EXPECT_ADAPTER="RTX 4090"
Exit 0 with one line naming the adapter, or 1 with one line saying what is wrong."""

from __future__ import annotations

import glob
import os
import sys

GPU_DEVICE_NODES = ("/dev/dri/renderD*", "/dev/nvidia0", "/dev/dxg")


def default_expectation() -> str:
    return "gpu" if any(glob.glob(p) for p in GPU_DEVICE_NODES) else "lavapipe"


def describe(info: dict) -> str:
    return (f"{info.get('device') or info.get('vendor') or '?'} ({info.get('backend_type', '?')}, "
            f"{info.get('adapter_type', '?')})")


def problem(info: dict | None, expect: str) -> str | None:
    """None when the adapter `info` (wgpu's adapter.info, or None for no adapter) is as expected,
    else the one line that says why not."""
    if info is None:
        return (f"no GPU adapter found, expected {expect}: install a Vulkan driver (Debian: apt-get install "
                f"mesa-vulkan-drivers), or set PDGS_EXPECT_ADAPTER")
    text = " ".join(str(info.get(k, "")) for k in ("vendor", "device", "description")).lower()
    is_cpu = str(info.get("adapter_type", "")).lower() == "cpu"
    key = expect.strip().lower()
    if key == "any":
        return None
    if key == "lavapipe":
        # lavapipe is llvmpipe behind Vulkan; llvmpipe behind OpenGL is wgpu's fallback when no
        # Vulkan driver is installed, and not what the player is meant to run on
        ok = ("llvmpipe" in text or "lavapipe" in text) and str(info.get("backend_type", "")).lower() == "vulkan"
    elif key == "gpu":
        ok = not is_cpu
    else:
        ok = key in text
    return None if ok else f"the adapter is {describe(info)}, expected {expect} (PDGS_EXPECT_ADAPTER)"


def main() -> int:
    expect = os.environ.get("PDGS_EXPECT_ADAPTER") or default_expectation()
    from pdgs.errors import PdgsError
    from pdgs.player.gpu.context import get_adapter

    try:
        info = dict(get_adapter().info)
    except PdgsError:
        info = None
    why = problem(info, expect)
    if why:
        print(f"check_adapter: error: {why}", file=sys.stderr)
        return 1
    print(f"check_adapter: {describe(info)}, as expected ({expect})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
