"""The GPU radix sort and prefix scan against numpy: stability with ties, odd sizes, and sizes
past 65,535 workgroups (small blocks make that cheap)."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.player.gpu.context import adapter_available

pytestmark = pytest.mark.skipif(not adapter_available(),
                                reason="no wgpu adapter (install mesa-vulkan-drivers)")


def _keys(n: int, seed: int, ties: int = 40) -> np.ndarray:
    rng = np.random.default_rng(seed)
    keys = rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32)
    few = rng.random(n) < 0.6
    keys[few] = rng.integers(0, ties, few.sum()) * 0x01010101  # many ties, in every digit
    return keys


@pytest.mark.parametrize("n", [0, 1, 7, 1023, 1024, 1025, 4097, 70_001, 300_007])
def test_sort_pairs_equals_stable_argsort(n):
    from pdgs.player.gpu.sort import sort_pairs

    keys = _keys(n, seed=n)
    sorted_keys, values = sort_pairs(keys, np.arange(n, dtype=np.uint32))
    order = np.argsort(keys, kind="stable")
    assert np.array_equal(values, order)
    assert np.array_equal(sorted_keys, keys[order])


def test_sort_keys_only_on_low_bits():
    from pdgs.player.gpu.sort import sort_pairs

    keys = _keys(50_000, seed=1)
    sorted_keys, _ = sort_pairs(keys, None, bits=12)  # three passes: only the low 12 bits order
    order = np.argsort(keys & 0xFFF, kind="stable")
    assert np.array_equal(sorted_keys, keys[order])


def test_sort_with_more_than_65535_workgroups():
    from pdgs.player.gpu.sort import sort_pairs

    n = 65_535 * 4 + 123  # blocks of 4 keys: 65,567 workgroups, a 2D dispatch
    keys = _keys(n, seed=5, ties=7)
    sorted_keys, values = sort_pairs(keys, np.arange(n, dtype=np.uint32), bits=4, workgroup=1, items=4)
    order = np.argsort(keys & 0xF, kind="stable")
    assert np.array_equal(values, order)


@pytest.mark.parametrize("n", [1, 1000, 1024, 70_000, 1_100_000])
def test_exclusive_scan(n):
    import wgpu

    from pdgs.player.gpu.context import get_device
    from pdgs.player.gpu.encoding import BindGroups, ParamsArena
    from pdgs.player.gpu.layouts import NUM_COUNTERS
    from pdgs.player.gpu.scan import PrefixScan

    dev = get_device()
    data = np.random.default_rng(n).integers(0, 1000, n).astype(np.uint32)
    u = wgpu.BufferUsage
    buf = dev.create_buffer_with_data(data=data, usage=u.STORAGE | u.COPY_SRC)
    scan = PrefixScan(dev)
    sums = dev.create_buffer(size=scan.block_sums_bytes(n), usage=u.STORAGE)
    counters = dev.create_buffer(size=4 * NUM_COUNTERS, usage=u.STORAGE | u.COPY_SRC)
    arena = ParamsArena(dev)
    enc = dev.create_command_encoder()
    cp = enc.begin_compute_pass()
    scan.encode(cp, arena, BindGroups(), buf, sums, counters, n, total_slot=1)
    cp.end()
    arena.upload(dev.queue)
    dev.queue.submit([enc.finish()])
    out = np.frombuffer(dev.queue.read_buffer(buf), np.uint32)
    expected = np.concatenate([[0], np.cumsum(data, dtype=np.uint64)[:-1]]).astype(np.uint32)
    assert np.array_equal(out, expected)
    assert np.frombuffer(dev.queue.read_buffer(counters), np.uint32)[1] == data.sum()
