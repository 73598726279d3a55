"""Differentiable tile rasterization with a hand-written backward.

Forward per pixel, front to back (the reference rule): alpha = min(0.99, o exp(power)), skipped
below 1/255; the Gaussian whose T (1 - alpha) would fall below 1e-4 stops the pixel and is not
added; C = sum colour alpha T. Work is vectorised over chunks of 8x8 sub-tiles, B x 64 pixels x L
splats each, so that every tensor of a chunk stays in cache.

Backward, as the reference CUDA backward does, from values saved in the forward: with
w_i = alpha_i T_i, q_i = w_i <g, c_i> and r_i = alpha_i / (1 - alpha_i),
dL/dpower_i = alpha_i dL/dalpha_i = q_i - r_i (sum_{j>i} q_j + g_T T_final).
The exponent is one small matrix product of per-pair coefficients with per-pixel monomials
(1, u, v, u^2, v^2, uv), u and v measured from the sub-tile origin to keep float32 exact enough.
"""

from __future__ import annotations

import functools

import numpy as np
import torch
import torch.nn.functional as F

from pdgs.trainer.render.tiles import SUB, SUB_PIXELS, use_compiled_keep

ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.99
T_MIN = 1e-4
# threshold() keeps x > th: the float32 just below 1/255 keeps exactly alpha >= 1/255.
_ALPHA_KEEP = float(np.nextafter(np.float32(ALPHA_MIN), np.float32(0)))
# Packed per-splat row: mean (2), conic (3), opacity (1), colour (3).
_PACK = 9


@functools.lru_cache(maxsize=8)
def _monomials(dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """[64, 6] (1, u, v, u^2, v^2, uv) for the pixels of a sub-tile, row-major."""
    i = torch.arange(SUB_PIXELS, dtype=torch.float64)
    u, v = i % SUB, torch.div(i, SUB, rounding_mode="floor")
    return torch.stack([torch.ones_like(u), u, v, u * u, v * v, u * v], -1).to(device=device, dtype=dtype)


def _coefficients(m: torch.Tensor, con: torch.Tensor) -> torch.Tensor:
    """m: [..., 2] mean relative to the sub-tile origin, con: [..., 3] conic -> [..., 6] such that
    power(u, v) = -0.5 (a dx^2 + c dy^2) - b dx dy = monomials(u, v) . coef, dx = u - mx."""
    mx, my = m[..., 0], m[..., 1]
    a, b, c = con[..., 0], con[..., 1], con[..., 2]
    k1 = a * mx + b * my
    k2 = c * my + b * mx
    k0 = -0.5 * (mx * k1 + my * k2)
    return torch.stack([k0, k1, k2, -0.5 * a, -0.5 * c, -b], -1)


def _coefficients_backward(m, con, dk):
    """Chain rule of _coefficients: dk [..., 6] -> (dm [..., 2], dcon [..., 3])."""
    mx, my = m[..., 0], m[..., 1]
    a, b, c = con[..., 0], con[..., 1], con[..., 2]
    k1 = a * mx + b * my
    k2 = c * my + b * mx
    d0, d1, d2, d3, d4, d5 = dk.unbind(-1)
    dmx = -d0 * k1 + d1 * a + d2 * b
    dmy = -d0 * k2 + d1 * b + d2 * c
    da = -0.5 * d0 * mx * mx + d1 * mx - 0.5 * d3
    dc = -0.5 * d0 * my * my + d2 * my - 0.5 * d4
    db = -d0 * mx * my + d1 * my + d2 * mx - d5
    return torch.stack([dmx, dmy], -1), torch.stack([da, db, dc], -1)


def _unpack(rows: torch.Tensor, origin: torch.Tensor, valid: torch.Tensor):
    """rows: [B, L, 9] gathered splats -> mean relative to the sub-tile, conic, opacity, colour."""
    m = rows[..., 0:2] - origin[:, None, :].to(rows.dtype)
    return m, rows[..., 2:5], rows[..., 5] * valid, rows[..., 6:9]


def _chunk_backward(rows, origin, valid, feats, g_rgb, g_t, w, r, t_final):
    """Gradients of one chunk: g_rgb [B, 64, 3], g_t [B, 64] -> d_rows [B, L, 9]."""
    m, con, o, col = _unpack(rows, origin, valid)
    gc = torch.matmul(g_rgb, col.transpose(1, 2))  # [B, 64, L]
    q = w * gc
    tail = q.sum(-1, keepdim=True) + (g_t * t_final)[..., None]
    d_power = q - r * (tail - torch.cumsum(q, -1))
    d_power = torch.where(r >= 0, d_power, torch.zeros((), dtype=q.dtype, device=q.device))
    d_o = d_power.sum(1) / o.clamp_min(1e-30)  # dalpha/do = alpha / o
    d_col = torch.matmul(w.transpose(1, 2), g_rgb)  # [B, L, 3]
    d_coef = torch.matmul(d_power.transpose(1, 2), feats)  # [B, L, 6]
    d_m, d_con = _coefficients_backward(m, con, d_coef)
    return torch.cat([d_m, d_con, d_o[..., None], d_col], -1) * valid[..., None]




def _chunk_forward(rows: torch.Tensor, origin: torch.Tensor, valid: torch.Tensor, feats: torch.Tensor,
                   need_grad: bool):
    """rows [B, L, 9], origin [B, 2], valid [B, L], feats [64, 6] -> rgb [B, 64, 3], T [B, 64] and,
    with need_grad, what the backward needs: w [B, 64, L], r [B, 64, L], T."""
    m, con, o, col = _unpack(rows, origin, valid)
    # The true exponent is <= 0 (the conic is positive definite): clamp rounding, never skip.
    power = torch.clamp_max(torch.matmul(feats, _coefficients(m, con).transpose(1, 2)), 0.0)  # [B,64,L]
    alpha = torch.clamp_max(torch.exp(power) * o[:, None, :], ALPHA_MAX)
    alpha = torch.threshold(alpha, _ALPHA_KEEP, 0.0)
    one_minus = 1.0 - alpha
    t_after = torch.cumprod(one_minus, dim=-1)
    include = t_after >= T_MIN  # a prefix: T only decreases
    t_before = F.pad(t_after[..., :-1], (1, 0), value=1.0)
    zero = torch.zeros((), dtype=rows.dtype, device=rows.device)
    w = torch.where(include, alpha * t_before, zero)
    rgb = torch.matmul(w, col)  # [B, 64, 3]
    n_inc = include.sum(-1, keepdim=True)
    t_last = t_after.gather(-1, (n_inc - 1).clamp_min(0)).squeeze(-1)
    t_final = torch.where(n_inc.squeeze(-1) > 0, t_last, torch.ones_like(t_last))  # [B, 64]
    if not need_grad:
        return rgb, t_final, None
    # r = alpha / (1 - alpha) where the pair moves with power; -1 marks a clamped alpha (no
    # gradient through it), 0 an excluded or skipped pair.
    r = torch.where(include, alpha / one_minus, zero)
    r = torch.where(alpha >= ALPHA_MAX, -1.0, r)
    return rgb, t_final, (w, r, t_final)


_kernels = {"forward": _chunk_forward, "backward": _chunk_backward}


def _without_duck_sizing(fn):
    """fn under use_duck_shape=False: dynamic sizes that happen to be equal (a chunk of 64
    sub-tiles with lists of 64, or 2 sub-tiles beside the 2 coordinates) stay separate symbols
    instead of becoming a guard that the next chunk fails, i.e. a recompile."""
    from torch.fx.experimental import _config as fx_config

    @functools.wraps(fn)
    def call(*args):
        with fx_config.patch(use_duck_shape=False):
            return fn(*args)
    return call


def use_compiled_kernels(enabled: bool = True, shape_buckets: bool = False) -> None:
    """Run the per-chunk math through torch.compile (dynamic shapes): a training step about 1.25x
    faster on the CPU after about 40 s of compilation (`benchmarks/train.py --variants baseline quick
    quick-eager`), so worth it for training, not for a few renders.
    shape_buckets (with render(shape_buckets=True)): no duck sizing, so that the kernels compile
    once per mode (with and without gradients) whatever the chunk shapes; and the per-pair test
    of the tile intersection compiled too."""
    if enabled:
        wrap = _without_duck_sizing if shape_buckets else (lambda f: f)
        _kernels["forward"] = wrap(torch.compile(_chunk_forward, dynamic=True))
        _kernels["backward"] = wrap(torch.compile(_chunk_backward, dynamic=True))
    else:
        _kernels.update(forward=_chunk_forward, backward=_chunk_backward)
    use_compiled_keep(enabled and shape_buckets)  # the tile intersection's per-pair test too


class RasterizeFunction(torch.autograd.Function):
    """(mean2d [V,2], conic [V,3], opacity [V], color [V,3]) -> (rgb [H*W,3], T [H*W])."""

    @staticmethod
    def forward(ctx, mean2d, conic, opacity, color, chunks, num_pixels):
        packed = torch.cat([mean2d, conic, opacity[:, None], color], dim=1)  # [V, 9]
        rgb = packed.new_zeros((num_pixels + 1, 3))  # the spare last row takes off-image pixels
        trans = packed.new_ones((num_pixels + 1,))
        need_grad = any(ctx.needs_input_grad[:4])
        feats = _monomials(packed.dtype, packed.device)
        saved = []
        for ch in chunks:
            rows = packed[ch.splat]  # [B, L, 9]
            c, t, keep = _kernels["forward"](rows, ch.origin, ch.valid, feats, need_grad)
            pix = ch.pixel.reshape(-1)
            rgb.index_copy_(0, pix, c.reshape(-1, 3))
            trans.index_copy_(0, pix, t.reshape(-1))
            if need_grad:
                saved.append((rows, *keep))
        ctx.chunks, ctx.saved_chunks, ctx.num_splats = chunks, saved, packed.shape[0]
        return rgb[:num_pixels], trans[:num_pixels]

    @staticmethod
    def backward(ctx, grad_rgb, grad_trans):
        # Autograd materialises unused output gradients as zeros, so both are tensors.
        g_rgb_all = F.pad(grad_rgb, (0, 0, 0, 1))  # zero gradient for the spare row
        g_t_all = F.pad(grad_trans, (0, 1))
        grad = grad_rgb.new_zeros((ctx.num_splats, _PACK))
        feats = _monomials(grad.dtype, grad.device)
        for ch, (rows, w, r, t_final) in zip(ctx.chunks, ctx.saved_chunks, strict=True):
            d_rows = _kernels["backward"](rows, ch.origin, ch.valid, feats, g_rgb_all[ch.pixel],
                                          g_t_all[ch.pixel], w, r, t_final)
            grad.index_add_(0, ch.splat.reshape(-1), d_rows.reshape(-1, _PACK))
        ctx.chunks = ctx.saved_chunks = None
        return grad[:, 0:2], grad[:, 2:5], grad[:, 5], grad[:, 6:9], None, None
