"""Portable GPU radix sort of u32 keys (with optional u32 values): LSD, 4 bits per pass,
reduce-then-scan (count, scan of the digit histogram, scatter), no subgroups, no look-back and no
atomics in ranking, so it is stable. Also `sort_pairs`, a one-shot host helper for tests."""

from __future__ import annotations

import numpy as np

from pdgs.player.gpu.encoding import BindGroups, ParamsArena, run_kernel
from pdgs.player.gpu.layouts import NO_SLOT, NUM_COUNTERS
from pdgs.player.gpu.scan import PrefixScan
from pdgs.player.gpu.shaders import kernel

RADIX_BITS = 4


class RadixSort:
    """Encodes the passes of a stable sort on bits [shift, shift + 4 * passes) of the keys."""

    def __init__(self, device, with_values: bool = True, workgroup: int = 64, items: int = 16,
                 scan: PrefixScan | None = None):
        c = {"WORKGROUP": workgroup, "ITEMS": items}
        self.count = kernel(device, "sort_count", **c)
        self.scatter = kernel(device, "sort_scatter", WITH_VALUES=with_values, **c)
        self.scan = scan or PrefixScan(device)
        self.block = workgroup * items
        self.with_values = with_values

    def num_blocks(self, length: int) -> int:
        return max(1, -(-length // self.block))

    def histogram_bytes(self, length: int) -> int:
        return 4 * 16 * self.num_blocks(length)

    def block_sums_bytes(self, length: int) -> int:
        return self.scan.block_sums_bytes(16 * self.num_blocks(length))

    def encode(self, cpass, arena: ParamsArena, binds: BindGroups, *, keys, values, keys_tmp, values_tmp,
               histogram, block_sums, counters, length: int, count_slot: int = NO_SLOT, shift: int = 0,
               passes: int = 8):
        """Sort the first min(length, counters[count_slot]) entries; `length` bounds the dispatch.

        keys/values: [>= length] u32, the input; *_tmp: the same sizes, ping-pong space (values
        buffers may be small dummies when with_values is False). Returns (keys, values) buffers
        holding the result: the inputs when `passes` is even, the tmp buffers when odd.
        """
        nb = self.num_blocks(length)
        src, dst = (keys, values), (keys_tmp, values_tmp)
        for p in range(passes):
            off = arena.add(length=length, count_slot=count_slot, shift=shift + RADIX_BITS * p, num_blocks=nb)
            run_kernel(cpass, binds, self.count, nb, off, params=arena.buffer, counters=counters,
                       keys=src[0], histogram=histogram)
            self.scan.encode(cpass, arena, binds, histogram, block_sums, counters, 16 * nb)
            run_kernel(cpass, binds, self.scatter, nb, off, params=arena.buffer, counters=counters,
                       keys_in=src[0], values_in=src[1], histogram=histogram, keys_out=dst[0],
                       values_out=dst[1])
            src, dst = dst, src
        return src


def sort_pairs(keys: np.ndarray, values: np.ndarray | None = None, bits: int = 32, device=None,
               workgroup: int = 64, items: int = 16) -> tuple[np.ndarray, np.ndarray | None]:
    """Stable sort of u32 `keys` [n] on their low `bits` bits, carrying `values` [n] (host helper)."""
    import wgpu

    from pdgs.player.gpu.context import get_device

    device = device or get_device()
    keys = np.ascontiguousarray(keys, np.uint32)
    n = keys.shape[0]
    with_values = values is not None
    sorter = RadixSort(device, with_values=with_values, workgroup=workgroup, items=items)
    U = wgpu.BufferUsage
    storage = U.STORAGE | U.COPY_SRC | U.COPY_DST

    def buf(data_or_size):
        if isinstance(data_or_size, np.ndarray):
            data = data_or_size if data_or_size.size else np.zeros(1, np.uint32)
            return device.create_buffer_with_data(data=data, usage=storage)
        return device.create_buffer(size=max(4, data_or_size), usage=storage)

    k, kt = buf(keys), buf(4 * n)
    if with_values:
        v, vt = buf(np.ascontiguousarray(values, np.uint32)), buf(4 * n)
    else:
        v, vt = buf(4), buf(4)
    arena, binds = ParamsArena(device), BindGroups()
    encoder = device.create_command_encoder()
    cpass = encoder.begin_compute_pass()
    out_k, out_v = sorter.encode(
        cpass, arena, binds, keys=k, values=v, keys_tmp=kt, values_tmp=vt,
        histogram=buf(sorter.histogram_bytes(n)), block_sums=buf(sorter.block_sums_bytes(n)),
        counters=buf(4 * NUM_COUNTERS), length=n, passes=-(-bits // RADIX_BITS),
    )
    cpass.end()
    arena.upload(device.queue)
    device.queue.submit([encoder.finish()])
    sorted_keys = np.frombuffer(device.queue.read_buffer(out_k), np.uint32)[:n].copy()
    sorted_values = None
    if with_values:
        sorted_values = np.frombuffer(device.queue.read_buffer(out_v), np.uint32)[:n].copy()
    return sorted_keys, sorted_values
