"""Which splats each 8x8 sub-tile evaluates, in depth order, grouped into work chunks.

Id spaces: `splat` indexes the visible Splats (0..V-1); `pair` indexes (sub-tile, splat)
intersections sorted by sub-tile then depth; `subtile` is sy * subtiles_x + sx.

A splat enters the sub-tiles of its 16x16 tile rect (the reference rule), minus those where its
alpha stays below 1/255 on every pixel (the reference skips it there, so the image is unchanged):
the exact minimum of the quadratic form over the sub-tile's pixel rectangle decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

TILE = 16  # the reference tile edge: tile rects are in these units
SUB = 8  # sub-tile edge in pixels
SUB_PIXELS = SUB * SUB
ALPHA_MIN = 1.0 / 255.0


@dataclass
class Chunk:
    """B sub-tiles padded to the longest list L among them.

    splat: [B, L] int64 splat id (0 where padded), valid: [B, L] bool,
    origin: [B, 2] float pixel coordinate of each sub-tile's top-left pixel,
    pixel: [B, 64] int64 flat pixel index y * W + x; H * W (one spare row) for pixels outside the image.
    """

    splat: torch.Tensor
    valid: torch.Tensor
    origin: torch.Tensor
    pixel: torch.Tensor


def _min_quadratic_over_rect(a, b, c, xlo, xhi, ylo, yhi):
    """min of a dx^2 + 2 b dx dy + c dy^2 over [xlo, xhi] x [ylo, yhi] (a, c > 0, ac > b^2)."""
    best = None
    for x in (xlo, xhi):
        y = torch.clamp(-b * x / c, ylo, yhi)
        q = a * x * x + 2 * b * x * y + c * y * y
        best = q if best is None else torch.minimum(best, q)
    for y in (ylo, yhi):
        x = torch.clamp(-b * y / a, xlo, xhi)
        best = torch.minimum(best, a * x * x + 2 * b * x * y + c * y * y)
    inside = (xlo <= 0) & (xhi >= 0) & (ylo <= 0) & (yhi >= 0)
    return torch.where(inside, torch.zeros_like(best), best)


def _pair_keep(mean2d, conic, opacity, splat, local, wdt, sx0, sy0, width: int, height: int):
    """Candidate pairs (splat [P], its `local` index in the splat's clipped sub-tile rect, whose
    width and corner are wdt, sx0, sy0 [V]) -> (keep [P] bool: alpha reaches 1/255 on some pixel of
    the sub-tile, subtile [P] int64)."""
    w = wdt[splat]
    sx = sx0[splat] + local % w
    sy = sy0[splat] + local // w
    m = mean2d[splat]
    con = conic[splat]
    xlo = sx.to(m.dtype) * SUB - m[:, 0]
    ylo = sy.to(m.dtype) * SUB - m[:, 1]
    xhi = torch.clamp((sx + 1) * SUB - 1, max=width - 1).to(m.dtype) - m[:, 0]
    yhi = torch.clamp((sy + 1) * SUB - 1, max=height - 1).to(m.dtype) - m[:, 1]
    q = _min_quadratic_over_rect(con[:, 0], con[:, 1], con[:, 2], xlo, xhi, ylo, yhi)
    limit = 2.0 * torch.log(torch.clamp_min(opacity[splat] / ALPHA_MIN, 1e-30))
    return q <= limit + 1e-3, sy * ((width + SUB - 1) // SUB) + sx


_kernels = {"keep": _pair_keep}


def use_compiled_keep(enabled: bool) -> None:
    """torch.compile the per-pair test of intersect (dynamic shapes): some 60 elementwise passes
    over every candidate pair fused into one; the trainer's speed settings turn it on."""
    _kernels["keep"] = torch.compile(_pair_keep, dynamic=True) if enabled else _pair_keep


def intersect(mean2d, conic, opacity, depth, rect, width: int, height: int,
              region: tuple[int, int, int, int] | None = None):
    """-> (pair_splat [P] int64, pair_subtile [P] int64), sorted by (subtile, depth, splat id).
    region: (sx0, sy0, sx1, sy1) half-open in sub-tiles: only pairs inside it (None: the image)."""
    dev = mean2d.device
    sx_n, sy_n = math.ceil(width / SUB), math.ceil(height / SUB)
    per_tile = TILE // SUB
    rx0, ry0, rx1, ry1 = (0, 0, sx_n, sy_n) if region is None else region
    sx0 = torch.clamp(rect[:, 0] * per_tile, min=rx0)
    sy0 = torch.clamp(rect[:, 1] * per_tile, min=ry0)
    sx1 = torch.clamp(rect[:, 2] * per_tile, max=min(sx_n, rx1))
    sy1 = torch.clamp(rect[:, 3] * per_tile, max=min(sy_n, ry1))
    wdt = (sx1 - sx0).clamp_min(0)
    counts = wdt * (sy1 - sy0).clamp_min(0)
    v = mean2d.shape[0]
    splat = torch.repeat_interleave(torch.arange(v, device=dev), counts)
    first = torch.cumsum(counts, 0) - counts
    local = torch.arange(splat.shape[0], device=dev) - first[splat]
    keep, subtile = _kernels["keep"](mean2d, conic, opacity, splat, local, wdt, sx0, sy0, width, height)
    splat, subtile = splat[keep], subtile[keep]
    depth_rank = torch.empty(v, dtype=torch.int64, device=dev)
    depth_rank[torch.sort(depth, stable=True).indices] = torch.arange(v, device=dev)
    order = torch.sort(subtile * max(v, 1) + depth_rank[splat]).indices
    return splat[order], subtile[order]


def plan_chunks(pair_splat, pair_subtile, width: int, height: int, budget: int = 1 << 18,
                min_batch: int = 1, min_length: int = 1) -> list[Chunk]:
    """Group sub-tiles of similar list length into chunks of about `budget` (pair, pixel) elements.

    Shape buckets for torch.compile: every chunk gets at least `min_batch` sub-tiles (padded with
    empty ones whose pixels are the spare row H * W) and lists padded to at least `min_length`, so
    that the compiled kernels never meet the sizes 0, 1 (and 2) that dynamic shapes specialise on
    and recompile for. Padding is invalid entries: the image is unchanged."""
    dev = pair_splat.device
    sx_n, sy_n = math.ceil(width / SUB), math.ceil(height / SUB)
    n_sub = sx_n * sy_n
    lengths = torch.bincount(pair_subtile, minlength=n_sub)
    starts = torch.cumsum(lengths, 0) - lengths
    order = torch.sort(lengths, descending=True, stable=True).indices
    lens_sorted = lengths[order].tolist()
    uv = torch.arange(SUB_PIXELS, device=dev)
    du, dv = uv % SUB, uv // SUB
    chunks = []
    i = 0
    while i < n_sub and lens_sorted[i] > 0:
        lmax = max(lens_sorted[i], min_length)
        b = max(1, min_batch, budget // (SUB_PIXELS * lmax))
        sel = order[i:i + b]
        sel = sel[lengths[sel] > 0]
        i += b
        lens = lengths[sel]
        pad = max(0, min_batch - sel.shape[0])
        if pad:  # empty sub-tiles: no valid entry, every pixel the spare row
            sel = torch.cat([sel, torch.full((pad,), n_sub, dtype=sel.dtype, device=dev)])
            lens = torch.cat([lens, torch.zeros(pad, dtype=lens.dtype, device=dev)])
        ar = torch.arange(lmax, device=dev)
        valid = ar[None, :] < lens[:, None]
        idx = torch.where(valid, starts[sel.clamp_max(n_sub - 1), None] + ar[None, :],
                          torch.zeros_like(valid, dtype=torch.int64))
        splat = torch.where(valid, pair_splat[idx], torch.zeros_like(idx))
        ox, oy = (sel % sx_n) * SUB, (sel // sx_n) * SUB
        px, py = ox[:, None] + du[None], oy[:, None] + dv[None]
        inside = (px < width) & (py < height) & (sel < n_sub)[:, None]
        pixel = torch.where(inside, py * width + px, torch.full_like(px, width * height))
        origin = torch.stack([ox, oy], -1)
        chunks.append(Chunk(splat, valid, origin, pixel))
    return chunks


def region_around(points: torch.Tensor, margin: float, width: int, height: int) -> tuple[int, int, int, int]:
    """The sub-tile rect (sx0, sy0, sx1, sy1), half-open, covering pixel points [P, 2] (u, v) plus
    `margin` pixels on every side, clipped to the image; render(region=...) takes it."""
    sx_n, sy_n = math.ceil(width / SUB), math.ceil(height / SUB)
    lo = (points.detach().amin(0) - margin).tolist()
    hi = (points.detach().amax(0) + margin).tolist()
    sx0 = min(max(0, math.floor(lo[0] / SUB)), sx_n)
    sy0 = min(max(0, math.floor(lo[1] / SUB)), sy_n)
    sx1 = max(sx0, min(sx_n, math.floor(hi[0] / SUB) + 1))
    sy1 = max(sy0, min(sy_n, math.floor(hi[1] / SUB) + 1))
    return sx0, sy0, sx1, sy1
