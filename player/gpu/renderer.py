"""The player's Gaussian splatting renderer: WGSL compute passes (project, compact, depth sort,
gather, emit, tile sort, tile ranges, rasterize) recorded in one command encoder, one submit and
one readback per frame, with buffers kept and grown across frames."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pdgs.errors import PdgsError
from pdgs.gaussians import GaussianCloud
from pdgs.player.gpu.context import get_device, has_timestamps
from pdgs.player.gpu.encoding import BindGroups, ParamsArena, run_kernel
from pdgs.player.gpu.layouts import (
    LIST_ROW,
    NUM_COUNTERS,
    PROJECTED_DTYPE,
    SLOT_NUM_INTERSECTIONS,
    SLOT_NUM_VISIBLE,
    SPLATS_PER_ROW,
    TILE_SIZE,
    camera_record,
)
from pdgs.player.gpu.scan import PrefixScan
from pdgs.player.gpu.shaders import kernel
from pdgs.player.gpu.sort import RadixSort

STAGES = ("project", "compact", "depth_sort", "gather", "emit", "tile_sort", "tile_ranges", "rasterize")
# Entries of one tile's list per rasterizer dispatch: under lavapipe's 65,535 loop iterations.
RASTER_SEGMENT = 60000
RASTER_STRIPS = 8  # 32 pixels per invocation: 8 invocations (one lavapipe SIMD group) per tile
# Radix sort blocks of 16 invocations x 64 keys: the fastest shape measured on lavapipe.
SORT_WORKGROUP, SORT_ITEMS = 16, 64
# Intersection passes are sized for last frame's count times this margin, not the whole buffer.
BOUND_MARGIN = 1.25
# The emit loop walks a Gaussian's whole rect (plus any padding) within the same loop limit.
MAX_TILES = 32768
MAX_TEXTURE_ROWS = 16384
WORKGROUP = 64


@dataclass
class RenderResult:
    image: np.ndarray  # [H, W, 3] float32, C + T * background
    alpha: np.ndarray  # [H, W] float32, 1 - T
    timings_ms: dict[str, float] | None  # per-stage GPU time when timing was requested


@dataclass
class FrameStats:
    num_gaussians: int
    num_visible: int
    num_intersections: int
    capacity: int
    renders: int  # 2 when the intersection buffers had to grow and the frame was re-rendered


def _rows(count: int, per_row: int) -> int:
    return max(1, -(-count // per_row))


class GpuRenderer:
    """Renders a GaussianCloud from Cameras; set_scene once, then render per frame.

    The raw Gaussian buffers stay on the GPU as separate storage buffers (a deformation pass may
    rewrite `means_buffer` between frames): means [N, 4] (xyz, 0), scales_opacity [N, 4]
    (log scales, raw opacity), quats [N, 4] (w, x, y, z), sh [N * K, 4] (rgb, 0).
    """

    def __init__(self, device=None, timing: bool = False):
        import wgpu

        self._wgpu = wgpu
        self.device = device or get_device()
        self.timing = bool(timing) and has_timestamps(self.device)
        self.arena = ParamsArena(self.device)
        self.binds = BindGroups()
        self.scan = PrefixScan(self.device)
        self.depth_sort = RadixSort(self.device, with_values=True, workgroup=SORT_WORKGROUP, items=SORT_ITEMS,
                                    scan=self.scan)
        self._buffers: dict[str, object] = {}
        self._sizes: dict[str, int] = {}
        self._textures: dict[str, tuple] = {}
        self.num_gaussians = 0
        self.sh_degree = 0
        self.capacity = 0  # allocated intersection entries
        self.bound = 0  # intersection entries this frame's passes cover (<= capacity)
        self.last_stats: FrameStats | None = None
        # Sort (tile, s) key-value pairs even where packed (tile << bits | s) keys fit (tests).
        self.force_pairs = False
        self.strips = RASTER_STRIPS
        # Passes recorded before `project` in the frame's encoder, e.g. a deformation (add_pre_pass).
        self._pre_passes: list[tuple[str, Callable]] = []
        self._query_set = None
        self._make_query_set()
        self._camera_buffer = self.device.create_buffer(
            label="camera", size=256, usage=wgpu.BufferUsage.UNIFORM | wgpu.BufferUsage.COPY_DST)
        self.set_scene(GaussianCloud(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0),
                                     np.zeros((0, 1, 3))))

    # -- stages ----------------------------------------------------------------------------

    @property
    def stages(self) -> tuple[str, ...]:
        """The frame's compute passes in order: the pre-passes, then STAGES."""
        return tuple(name for name, _ in self._pre_passes) + STAGES

    def add_pre_pass(self, name: str, record: Callable) -> None:
        """Record `record(compute_pass)` in a compute pass of its own before `project`, in the same
        command encoder and submit as the frame (timed as stage `name` when timing is on). It runs
        again if the frame is re-rendered, so it must only depend on state set before render()."""
        if name in self.stages or name == "total":
            raise ValueError(f"a stage named {name!r} already exists")
        self._pre_passes.append((name, record))
        self._make_query_set()

    def _make_query_set(self) -> None:
        if self.timing:
            self._query_set = self.device.create_query_set(type=self._wgpu.QueryType.timestamp,
                                                           count=2 * len(self.stages))

    # -- buffers ---------------------------------------------------------------------------

    def _buffer(self, name: str, size: int, usage=None):
        """A storage buffer of at least `size` bytes, reallocated (bigger) when needed."""
        size = max(16, (size + 15) // 16 * 16)
        if self._sizes.get(name, -1) < size:
            u = self._wgpu.BufferUsage
            self._buffers[name] = self.device.create_buffer(
                label=name, size=size, usage=usage or (u.STORAGE | u.COPY_SRC | u.COPY_DST))
            self._sizes[name] = size
            self.binds.clear()
        return self._buffers[name]

    def _texture(self, name: str, width: int, rows: int, fmt: str):
        have = self._textures.get(name)
        if have is None or have[1] < rows:
            t = self._wgpu.TextureUsage
            tex = self.device.create_texture(label=name, size=(width, rows, 1), format=fmt,
                                             usage=t.TEXTURE_BINDING | t.COPY_DST)
            self._textures[name] = (tex, rows, tex.create_view())
            self.binds.clear()
        return self._textures[name]

    @property
    def means_buffer(self):
        """The scene's means [N, 4] float32 (xyz, 0): a deformation pass may write it between frames."""
        return self._buffers["means"]

    @property
    def scene_buffers(self) -> dict:
        """The raw Gaussian storage buffers: means, scales_opacity, quats [N, 4]; sh [N * K, 4]."""
        return {k: self._buffers[k] for k in ("means", "scales_opacity", "quats", "sh")}

    def set_scene(self, cloud: GaussianCloud) -> None:
        """Upload a cloud (means [N,3], log_scales [N,3], quats [N,4], opacity_raw [N], sh [N,K,3])."""
        n = len(cloud)
        k = cloud.sh.shape[1]
        limits = self.device.limits
        max_binding = limits.get("max-storage-buffer-binding-size", 128 << 20)
        if n * k * 16 > max_binding or _rows(n, SPLATS_PER_ROW) > MAX_TEXTURE_ROWS:
            raise PdgsError(f"{n} Gaussians of SH degree {cloud.sh_degree} exceed this GPU's buffer limits")
        self.num_gaussians = n
        self.sh_degree = cloud.sh_degree
        pad4 = np.zeros((n, 4), np.float32)
        means = pad4.copy()
        means[:, :3] = cloud.means
        scales = pad4.copy()
        scales[:, :3] = cloud.log_scales
        scales[:, 3] = cloud.opacity_raw
        sh = np.zeros((n, k, 4), np.float32)
        sh[:, :, :3] = cloud.sh
        q = self.device.queue
        for name, data in (("means", means), ("scales_opacity", scales), ("quats", cloud.quats), ("sh", sh)):
            buf = self._buffer(name, data.nbytes)
            if data.nbytes:
                q.write_buffer(buf, 0, np.ascontiguousarray(data, np.float32))
        # Per-Gaussian scratch.
        self._buffer("projected", n * PROJECTED_DTYPE.itemsize)
        for name in ("visible_flags", "tile_counts", "depth_keys", "depth_keys_tmp", "gaussian_ids",
                     "gaussian_ids_tmp", "intersection_offsets"):
            self._buffer(name, 4 * n)
        rows = _rows(n, SPLATS_PER_ROW)
        self._buffer("splats", rows * SPLATS_PER_ROW * 3 * 16)
        self._texture("splat_tex", 3 * SPLATS_PER_ROW, rows, "rgba32float")
        self._buffer("counters", 4 * NUM_COUNTERS)
        if self.capacity == 0:
            self._grow(max(8 * n, 1 << 16))
        self.bound = self.capacity

    def _grow(self, wanted: int) -> None:
        capacity = _rows(wanted, LIST_ROW) * LIST_ROW
        max_binding = self.device.limits.get("max-storage-buffer-binding-size", 128 << 20)
        if capacity * 4 > max_binding or capacity // LIST_ROW > MAX_TEXTURE_ROWS:
            raise PdgsError(f"{wanted} tile intersections exceed this GPU's buffer limits")
        self.capacity = capacity
        self.bound = capacity
        for name in ("isect_keys", "isect_keys_tmp", "isect_values", "isect_values_tmp"):
            self._buffer(name, 4 * capacity)
        self._texture("list_tex", LIST_ROW, capacity // LIST_ROW, "r32uint")

    # -- frame -----------------------------------------------------------------------------

    def render(self, camera) -> RenderResult:
        """Render the scene from a pdgs.camera.Camera; image [H, W, 3], alpha [H, W] float32."""
        tiles_x = -(-camera.width // TILE_SIZE)
        tiles_y = -(-camera.height // TILE_SIZE)
        num_tiles = tiles_x * tiles_y
        if num_tiles > MAX_TILES:
            raise PdgsError(f"{camera.width}x{camera.height} has {num_tiles} tiles; "
                            f"at most {MAX_TILES} are supported")
        self.device.queue.write_buffer(self._camera_buffer, 0,
                                       camera_record(camera, self.num_gaussians, self.sh_degree).tobytes())
        renders = 0
        while True:
            renders += 1
            out, counters, timings = self._render_once(camera, tiles_x, tiles_y)
            wanted = int(counters[SLOT_NUM_INTERSECTIONS])
            fits = wanted <= self.bound
            if wanted > self.capacity:
                self._grow(int(wanted * BOUND_MARGIN))
            self.bound = min(self.capacity, _rows(int(wanted * BOUND_MARGIN), LIST_ROW) * LIST_ROW)
            if fits:
                break
        self.last_stats = FrameStats(self.num_gaussians, int(counters[SLOT_NUM_VISIBLE]), wanted,
                                     self.capacity, renders)
        return RenderResult(out[..., :3].copy(), out[..., 3].copy(), timings)

    def _pass(self, encoder, stage: str):
        if not self.timing:
            return encoder.begin_compute_pass(label=stage)
        i = self.stages.index(stage)
        return encoder.begin_compute_pass(label=stage, timestamp_writes={
            "query_set": self._query_set, "beginning_of_pass_write_index": 2 * i,
            "end_of_pass_write_index": 2 * i + 1})

    def _render_once(self, camera, tiles_x: int, tiles_y: int):
        wgpu = self._wgpu
        dev = self.device
        n = self.num_gaussians
        num_tiles = tiles_x * tiles_y
        width, height = camera.width, camera.height
        b = self._buffers
        tile_bits = max(1, int(num_tiles).bit_length())  # room for the sentinel id num_tiles
        sorted_bits = 32 - tile_bits
        packed = n <= (1 << sorted_bits) and not self.force_pairs
        tile_passes = -(-tile_bits // 4)
        cap = self.bound

        # Scratch shared by every scan and both sorts (used one after another).
        hist_len = max(self.depth_sort.histogram_bytes(n), 4 * 16 * (-(-cap // self.depth_sort.block)))
        histogram = self._buffer("histogram", hist_len)
        block_sums = self._buffer("block_sums", self.scan.block_sums_bytes(max(hist_len // 4, n)))
        tile_ranges = self._buffer("tile_ranges", 8 * num_tiles)
        state = self._buffer("pixel_state", 16 * width * height)
        image = self._buffer("image", 16 * width * height)
        u = wgpu.BufferUsage
        stages = self.stages
        readback_bytes = 16 * width * height + 16 + 16 * len(stages)
        staging = self._buffer("staging", readback_bytes, usage=u.MAP_READ | u.COPY_DST)
        if self.timing:
            resolve = self._buffer("timestamps", 16 * len(stages), usage=u.QUERY_RESOLVE | u.COPY_SRC)
        splat_tex = self._textures["splat_tex"]
        list_tex = self._textures["list_tex"]
        counters = b["counters"]
        tile_sort = RadixSort(dev, with_values=not packed, workgroup=SORT_WORKGROUP, items=SORT_ITEMS,
                              scan=self.scan)
        k_project = kernel(dev, "project", WORKGROUP=WORKGROUP, SH_DEGREE=self.sh_degree)
        k_compact = kernel(dev, "compact", WORKGROUP=WORKGROUP)
        k_gather = kernel(dev, "gather", WORKGROUP=WORKGROUP)
        k_emit = kernel(dev, "emit_intersections", WORKGROUP=WORKGROUP, PACKED=packed,
                        SORTED_BITS=sorted_bits)
        k_ranges = kernel(dev, "tile_ranges", WORKGROUP=WORKGROUP, TILE_SHIFT=sorted_bits if packed else 0)
        k_raster = kernel(dev, "rasterize", SEGMENT=RASTER_SEGMENT, STRIPS=self.strips,
                          LIST_MASK=((1 << sorted_bits) - 1) if packed else 0xFFFFFFFF)
        arena, binds, cam = self.arena, self.binds, self._camera_buffer
        arena.reset()
        groups = -(-n // WORKGROUP)
        enc = dev.create_command_encoder()

        for name, record in self._pre_passes:
            cp = self._pass(enc, name)
            record(cp)
            cp.end()

        cp = self._pass(enc, "project")
        run_kernel(cp, binds, k_project, groups, camera=cam, means=b["means"],
                   scales_opacity=b["scales_opacity"],
                   quats=b["quats"], sh=b["sh"], projected=b["projected"], visible_flags=b["visible_flags"],
                   tile_counts=b["tile_counts"])
        cp.end()

        cp = self._pass(enc, "compact")
        self.scan.encode(cp, arena, binds, b["visible_flags"], block_sums, counters, n, SLOT_NUM_VISIBLE)
        off = arena.add(length=n)
        run_kernel(cp, binds, k_compact, groups, off, params=arena.buffer, projected=b["projected"],
                   visible_from_gaussian=b["visible_flags"], depth_keys=b["depth_keys"],
                   gaussian_from_visible=b["gaussian_ids"])
        cp.end()

        cp = self._pass(enc, "depth_sort")
        _, gaussian_from_sorted = self.depth_sort.encode(
            cp, arena, binds, keys=b["depth_keys"], values=b["gaussian_ids"], keys_tmp=b["depth_keys_tmp"],
            values_tmp=b["gaussian_ids_tmp"], histogram=histogram, block_sums=block_sums, counters=counters,
            length=n, count_slot=SLOT_NUM_VISIBLE, passes=8)
        cp.end()

        cp = self._pass(enc, "gather")
        run_kernel(cp, binds, k_gather, groups, off, params=arena.buffer, counters=counters,
                   gaussian_from_sorted=gaussian_from_sorted, projected=b["projected"],
                   tile_counts=b["tile_counts"], splats=b["splats"],
                   intersection_offsets=b["intersection_offsets"])
        self.scan.encode(cp, arena, binds, b["intersection_offsets"], block_sums, counters, n,
                         SLOT_NUM_INTERSECTIONS)
        cp.end()
        enc.copy_buffer_to_texture(
            {"buffer": b["splats"], "offset": 0, "bytes_per_row": 3 * SPLATS_PER_ROW * 16,
             "rows_per_image": splat_tex[1]},
            {"texture": splat_tex[0]}, (3 * SPLATS_PER_ROW, splat_tex[1], 1))

        cp = self._pass(enc, "emit")
        off = arena.add(length=n, capacity=cap)
        run_kernel(cp, binds, k_emit, groups, off, camera=cam, params=arena.buffer, counters=counters,
                   splat_tex=splat_tex[2], intersection_offsets=b["intersection_offsets"],
                   keys=b["isect_keys"],
                   values=b["isect_values"])
        cp.end()

        cp = self._pass(enc, "tile_sort")
        keys, values = tile_sort.encode(
            cp, arena, binds, keys=b["isect_keys"], values=b["isect_values"], keys_tmp=b["isect_keys_tmp"],
            values_tmp=b["isect_values_tmp"], histogram=histogram, block_sums=block_sums, counters=counters,
            length=cap, count_slot=SLOT_NUM_INTERSECTIONS, shift=sorted_bits if packed else 0,
            passes=tile_passes)
        cp.end()
        list_rows = _rows(cap, LIST_ROW)
        enc.copy_buffer_to_texture(
            {"buffer": keys if packed else values, "offset": 0, "bytes_per_row": LIST_ROW * 4,
             "rows_per_image": list_rows},
            {"texture": list_tex[0]}, (LIST_ROW, list_rows, 1))
        enc.clear_buffer(tile_ranges)

        cp = self._pass(enc, "tile_ranges")
        off = arena.add(length=cap)
        run_kernel(cp, binds, k_ranges, -(-cap // WORKGROUP), off, camera=cam, params=arena.buffer,
                   counters=counters, keys=keys, tile_ranges=tile_ranges)
        cp.end()

        cp = self._pass(enc, "rasterize")
        for segment in range(max(1, math.ceil(n / RASTER_SEGMENT))):
            off = arena.add(segment=segment)
            run_kernel(cp, binds, k_raster, (tiles_x, tiles_y), off, camera=cam, params=arena.buffer,
                       tile_ranges=tile_ranges, sorted_from_intersection=list_tex[2], splat_tex=splat_tex[2],
                       state=state, image=image)
        cp.end()

        image_bytes = 16 * width * height
        enc.copy_buffer_to_buffer(image, 0, staging, 0, image_bytes)
        enc.copy_buffer_to_buffer(counters, 0, staging, image_bytes, 16)
        if self.timing:
            enc.resolve_query_set(self._query_set, 0, 2 * len(stages), resolve, 0)
            enc.copy_buffer_to_buffer(resolve, 0, staging, image_bytes + 16, 16 * len(stages))
        arena.upload(dev.queue)
        dev.queue.submit([enc.finish()])

        staging.map_sync(wgpu.MapMode.READ, 0, readback_bytes)
        try:
            raw = staging.read_mapped(0, readback_bytes, copy=False)
            data = np.frombuffer(raw, np.uint8)
            out = data[:image_bytes].view(np.float32).reshape(height, width, 4).copy()
            counters_host = data[image_bytes:image_bytes + 16].view(np.uint32).copy()
            timings = None
            if self.timing:
                ts = data[image_bytes + 16:readback_bytes].view(np.uint64).reshape(len(stages), 2)
                timings = {s: float(e - b_) / 1e6 for s, (b_, e) in zip(stages, ts, strict=True)}
                timings["total"] = float(ts[-1, 1] - ts[0, 0]) / 1e6
        finally:
            staging.unmap()
        return out, counters_host, timings


_default: GpuRenderer | None = None


def render_cloud(cloud: GaussianCloud, camera) -> np.ndarray:
    """One-shot render of `cloud` from `camera`: image [H, W, 3] float32."""
    global _default
    if _default is None:
        _default = GpuRenderer()
    _default.set_scene(cloud)
    return _default.render(camera).image
