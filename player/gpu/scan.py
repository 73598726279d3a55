"""GPU exclusive prefix sum of u32 arrays, in place: reduce, scan of block sums, add."""

from __future__ import annotations

from pdgs.player.gpu.encoding import BindGroups, ParamsArena, run_kernel
from pdgs.player.gpu.layouts import NO_SLOT
from pdgs.player.gpu.shaders import kernel


class PrefixScan:
    """Encodes an in-place exclusive scan of `length` u32s (length known on the host)."""

    def __init__(self, device, workgroup: int = 64, items: int = 16):
        c = {"WORKGROUP": workgroup, "ITEMS": items}
        self.reduce = kernel(device, "scan_reduce", **c)
        self.top = kernel(device, "scan_top", **c)
        self.add = kernel(device, "scan_add", **c)
        self.block = workgroup * items

    def num_blocks(self, length: int) -> int:
        return -(-length // self.block)

    def block_sums_bytes(self, length: int) -> int:
        return 4 * max(1, self.num_blocks(length))

    def encode(self, cpass, arena: ParamsArena, binds: BindGroups, data, block_sums, counters,
               length: int, total_slot: int = NO_SLOT) -> None:
        """data: [>= length] u32 (scanned in place); the total goes to counters[total_slot]."""
        off = arena.add(length=length, total_slot=total_slot)
        nb = self.num_blocks(length)
        run_kernel(cpass, binds, self.reduce, nb, off, params=arena.buffer, data=data, block_sums=block_sums)
        run_kernel(cpass, binds, self.top, 1, off, params=arena.buffer, block_sums=block_sums,
                   counters=counters)
        run_kernel(cpass, binds, self.add, nb, off, params=arena.buffer, block_sums=block_sums, data=data)
