"""Adaptive density control of 3DGS: clone small Gaussians with large screen-space gradients,
split large ones, prune transparent or oversized ones, reset opacities; under a Gaussian budget.
Children inherit their parent's group and mesh binding."""

from __future__ import annotations

import torch

from pdgs.trainer.avatar import Avatar
from pdgs.trainer.config import DensifyConfig  # noqa: F401  (the settings live with the others)
from pdgs.trainer.render.project import quat_to_rotmat


class Densifier:
    """Accumulates gradient statistics between densifications; `step` changes the avatar and
    the optimizer state together."""

    def __init__(self, cfg: DensifyConfig, extent: float, n: int, device=None):
        self.cfg, self.extent = cfg, float(extent)
        self.grad_sum = torch.zeros(n, device=device)
        self.count = torch.zeros(n, device=device)
        self.max_radius = torch.zeros(n, device=device)

    def state_dict(self) -> dict:
        return {"grad_sum": self.grad_sum, "count": self.count, "max_radius": self.max_radius}

    def load_state_dict(self, d: dict) -> None:
        self.grad_sum, self.count, self.max_radius = d["grad_sum"], d["count"], d["max_radius"]

    def accumulate(self, means2d_grad: torch.Tensor, radii: torch.Tensor, width: int, height: int) -> None:
        """means2d_grad [N, 2] in pixels; radii [N]."""
        vis = radii > 0
        scale = torch.tensor([width / 2.0, height / 2.0], device=means2d_grad.device)
        g = (means2d_grad * scale).norm(dim=-1)
        self.grad_sum += torch.where(vis, g, torch.zeros_like(g))
        self.count += vis.float()
        self.max_radius = torch.maximum(self.max_radius, radii.float())

    def maybe_step(self, step: int, avatar: Avatar, optimizer: torch.optim.Optimizer) -> dict:
        """Densify and prune at the configured steps; returns counts of what was done."""
        cfg, done = self.cfg, {}
        if cfg.start <= step <= cfg.stop and step % cfg.interval == 0:
            done = self._densify_and_prune(avatar, optimizer)
        if cfg.opacity_reset_interval and step % cfg.opacity_reset_interval == 0 and 0 < step <= cfg.stop:
            with torch.no_grad():
                cap = torch.logit(torch.tensor(0.01))
                avatar.opacity_raw.copy_(torch.minimum(avatar.opacity_raw, cap))
            _reset_state(optimizer, avatar.opacity_raw)
            done["opacity_reset"] = True
        return done

    def _densify_and_prune(self, avatar: Avatar, optimizer) -> dict:
        cfg = self.cfg
        with torch.no_grad():
            grads = self.grad_sum / self.count.clamp_min(1)
            big = torch.exp(avatar.log_scales).amax(-1) > cfg.percent_dense * self.extent
            hot = grads >= cfg.grad_threshold
            room = max(0, cfg.budget - len(avatar))
            clone, split = hot & ~big, hot & big
            # Under the budget, keep the hottest candidates (a split adds one net Gaussian).
            cand = (clone | split).nonzero().squeeze(1)
            if cand.numel() > room:
                keep = cand[torch.argsort(grads[cand], descending=True)[:room]]
                mask = torch.zeros_like(clone)
                mask[keep] = True
                clone, split = clone & mask, split & mask
            n0 = len(avatar)
            new = _children(avatar, clone, split)
            _append(avatar, optimizer, new)
            opacity = torch.sigmoid(avatar.opacity_raw)
            prune = opacity < cfg.min_opacity
            prune[:n0] |= split  # split parents are replaced by their two children
            if cfg.max_world_scale > 0:
                prune |= torch.exp(avatar.log_scales).amax(-1) > cfg.max_world_scale * self.extent
            if cfg.max_screen_radius > 0:
                radius = torch.cat([self.max_radius, torch.zeros(len(avatar) - n0, device=prune.device)])
                prune |= radius > cfg.max_screen_radius
            _keep(avatar, optimizer, ~prune)
            n = len(avatar)
            self.grad_sum = torch.zeros(n, device=prune.device)
            self.count = torch.zeros(n, device=prune.device)
            self.max_radius = torch.zeros(n, device=prune.device)
        return {"cloned": int(clone.sum()), "split": int(split.sum()), "pruned": int(prune.sum()), "total": n}


def _children(avatar: Avatar, clone: torch.Tensor, split: torch.Tensor) -> dict[str, torch.Tensor]:
    """New Gaussians: exact copies for `clone`, two samples inside the parent for `split`."""
    params = {k: getattr(avatar, k).detach() for k in Avatar.PARAMS}
    bufs = {k: getattr(avatar, k) for k in ("group", "bind_vertices", "bind_weights")}
    out = {k: [v[clone]] for k, v in {**params, **bufs}.items()}
    if split.any():
        idx = split.nonzero().squeeze(1).repeat(2)
        scales = torch.exp(params["log_scales"][idx])
        rot = quat_to_rotmat(params["quats"][idx])
        offset = (rot @ (torch.randn_like(scales) * scales)[..., None]).squeeze(-1)
        for k, v in {**params, **bufs}.items():
            child = v[idx].clone()
            if k == "means":
                child = child + offset
            elif k == "log_scales":
                child = child - torch.log(torch.tensor(1.6))
            out[k].append(child)
    return {k: torch.cat(v) for k, v in out.items()}


def _param_state(optimizer, param):
    for group in optimizer.param_groups:
        if any(p is param for p in group["params"]):
            return group, optimizer.state.get(param, {})
    raise KeyError("parameter not in optimizer")


def _replace(optimizer, old: torch.nn.Parameter, new: torch.nn.Parameter, state: dict) -> None:
    group, _ = _param_state(optimizer, old)
    group["params"] = [new if p is old else p for p in group["params"]]
    optimizer.state.pop(old, None)
    if state:
        optimizer.state[new] = state


def _append(avatar: Avatar, optimizer, new: dict) -> None:
    if new["means"].shape[0] == 0:
        return
    for k in Avatar.PARAMS:
        old = getattr(avatar, k)
        param = torch.nn.Parameter(torch.cat([old.detach(), new[k]]))
        _, state = _param_state(optimizer, old)
        state = {s: (torch.cat([v, torch.zeros_like(new[k])]) if torch.is_tensor(v) and v.shape == old.shape
                     else v) for s, v in state.items()}
        _replace(optimizer, old, param, state)
        setattr(avatar, k, param)
    for k in ("group", "bind_vertices", "bind_weights"):
        setattr(avatar, k, torch.cat([getattr(avatar, k), new[k]]))


def _keep(avatar: Avatar, optimizer, mask: torch.Tensor) -> None:
    if bool(mask.all()):
        return
    for k in Avatar.PARAMS:
        old = getattr(avatar, k)
        param = torch.nn.Parameter(old.detach()[mask].clone())
        _, state = _param_state(optimizer, old)
        state = {s: (v[mask] if torch.is_tensor(v) and v.shape == old.shape else v) for s, v in state.items()}
        _replace(optimizer, old, param, state)
        setattr(avatar, k, param)
    for k in ("group", "bind_vertices", "bind_weights"):
        setattr(avatar, k, getattr(avatar, k)[mask])


def _reset_state(optimizer, param) -> None:
    _, state = _param_state(optimizer, param)
    for v in state.values():
        if torch.is_tensor(v) and v.shape == param.shape:
            v.zero_()
