"""Command-encoding helpers shared by the GPU passes: per-dispatch parameter records, cached bind
groups, and 1D workgroup counts folded into the 65,535-per-dimension limit."""

from __future__ import annotations

import numpy as np

from pdgs.player.gpu.layouts import PARAMS_STRIDE, PASS_PARAMS_DTYPE

MAX_WORKGROUPS_X = 65535


def workgroups_2d(count: int) -> tuple[int, int]:
    """(x, y) workgroups covering `count` linear workgroups; shaders use wid.y * nwg.x + wid.x."""
    if count <= MAX_WORKGROUPS_X:
        return max(count, 0), 1
    y = -(-count // MAX_WORKGROUPS_X)
    return -(-count // y), y


def dispatch_linear(cpass, count: int) -> None:
    x, y = workgroups_2d(count)
    if x > 0:
        cpass.dispatch_workgroups(x, y, 1)


class ParamsArena:
    """PassParams records, one per dispatch, uploaded to one uniform buffer before each submit."""

    def __init__(self, device, capacity: int = 2048):
        import wgpu

        self.capacity = capacity
        self.buffer = device.create_buffer(
            label="pass_params", size=capacity * PARAMS_STRIDE,
            usage=wgpu.BufferUsage.UNIFORM | wgpu.BufferUsage.COPY_DST,
        )
        self._records = np.zeros((capacity, PARAMS_STRIDE // 4), np.uint32)  # [capacity, 64]
        self._fields = list(PASS_PARAMS_DTYPE.names)
        self.count = 0

    def reset(self) -> None:
        self.count = 0
        self._records[:] = 0

    def add(self, **fields: int) -> int:
        """Append one record; returns its dynamic offset in bytes."""
        if self.count >= self.capacity:
            raise RuntimeError("too many dispatches in one frame for the parameter buffer")
        row = self._records[self.count]
        for name, value in fields.items():
            row[self._fields.index(name)] = value
        self.count += 1
        return (self.count - 1) * PARAMS_STRIDE

    def upload(self, queue) -> None:
        if self.count:
            queue.write_buffer(self.buffer, 0, self._records[: self.count])


class BindGroups:
    """Bind groups cached by kernel and resources; clear() after reallocating buffers."""

    def __init__(self):
        self._cache: dict[tuple, tuple] = {}

    def get(self, kernel, **resources):
        key = (id(kernel), tuple(sorted((k, id(v)) for k, v in resources.items())))
        hit = self._cache.get(key)
        if hit is None:
            # Keep the resources alive with the group so that their ids are not reused.
            hit = (kernel.bind_group(**resources), kernel, resources)
            self._cache[key] = hit
        return hit[0]

    def clear(self) -> None:
        self._cache.clear()


def run_kernel(cpass, binds: BindGroups, kernel, workgroups, offset: int | None = None, **resources):
    """Set the pipeline and bind group, then dispatch (`workgroups` is linear or an (x, y) pair)."""
    cpass.set_pipeline(kernel.pipeline)
    group = binds.get(kernel, **resources)
    if kernel.dynamic:
        cpass.set_bind_group(0, group, [offset])
    else:
        cpass.set_bind_group(0, group)
    if isinstance(workgroups, tuple):
        if workgroups[0] > 0 and workgroups[1] > 0:
            cpass.dispatch_workgroups(workgroups[0], workgroups[1], 1)
    else:
        dispatch_linear(cpass, workgroups)
