"""GPU device acquisition: one cached wgpu device for the whole player process."""

from __future__ import annotations

import functools
import os
import tempfile

from pdgs.errors import PdgsError

NO_ADAPTER_MESSAGE = (
    "no GPU adapter found: install a Vulkan driver, e.g. on Debian "
    "`apt-get install mesa-vulkan-drivers` (Mesa's lavapipe CPU driver)"
)


def _quiet_headless_runtime_dir() -> None:
    """Headless machines often lack XDG_RUNTIME_DIR, and the Vulkan loader then prints an error
    line per start; give it a private folder instead."""
    if os.environ.get("XDG_RUNTIME_DIR"):
        return
    path = os.path.join(tempfile.gettempdir(), f"pdgs-runtime-{os.getuid()}")
    os.makedirs(path, mode=0o700, exist_ok=True)
    os.environ["XDG_RUNTIME_DIR"] = path


@functools.cache
def get_adapter():
    """The high-performance adapter, or PdgsError when the machine has none."""
    _quiet_headless_runtime_dir()
    import wgpu  # imported here so that importing the player stays light

    try:
        adapter = wgpu.gpu.request_adapter_sync(power_preference="high-performance")
    except RuntimeError as exc:  # wgpu raises RuntimeError when no backend finds an adapter
        raise PdgsError(NO_ADAPTER_MESSAGE) from exc
    if adapter is None:
        raise PdgsError(NO_ADAPTER_MESSAGE)
    return adapter


@functools.cache
def get_device():
    """The process-wide device; requests timestamp queries when the adapter offers them."""
    adapter = get_adapter()
    features = [f for f in ("timestamp-query",) if f in adapter.features]
    limits = adapter.limits
    required_limits = {
        key: limits[key]
        for key in ("max-storage-buffer-binding-size", "max-buffer-size",
                    "max-storage-buffers-per-shader-stage")
        if key in limits
    }
    return adapter.request_device_sync(required_features=features, required_limits=required_limits)


def has_timestamps(device) -> bool:
    return "timestamp-query" in device.features


def adapter_available() -> bool:
    """Whether a GPU adapter exists (for tests that skip without one)."""
    try:
        get_adapter()
    except PdgsError:
        return False
    return True
