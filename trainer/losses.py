"""Training losses: L1, D-SSIM, LPIPS (only with user-supplied weights), the lip landmark loss.

LPIPS needs ImageNet backbone weights that nothing installable here ships: `Lpips.load(paths)`
takes the user's files (torchvision's AlexNet state dict and the lpips package's linear heads,
or one file with both), and training falls back to D-SSIM when none is given.
"""

from __future__ import annotations

import functools
import os

import torch
import torch.nn.functional as F
from torch import nn

from pdgs.errors import PdgsError
from pdgs.lids import BLINK_CLOSED
from pdgs.mouth_box import mouth_box
from pdgs.trainer.config import check_draw_settings
from pdgs.trainer.prepare.rest import CLOSED_BELOW as LIPS_CLOSED


def l1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return (pred - target).abs().mean()


def mouth_l1(pred: torch.Tensor, target: torch.Tensor, lips: torch.Tensor, margin: float) -> torch.Tensor:
    """L1 of images [R, R, 3] inside the box around lip landmarks lips [L, 2] (pixels), widened by
    `margin` x the mouth width on each side (pdgs.mouth_box); 0 when the box is empty."""
    x0, y0, x1, y1 = mouth_box(lips.detach().cpu().numpy(), pred.shape[0], margin)
    if x1 <= x0 or y1 <= y0:
        return pred.new_zeros(())
    return l1(pred[y0:y1, x0:x1], target[y0:y1, x0:x1])


@functools.lru_cache(maxsize=4)
def _gauss_window(size: int, sigma: float, device, dtype) -> torch.Tensor:
    x = torch.arange(size, dtype=torch.float64) - size // 2
    g = torch.exp(-x * x / (2 * sigma * sigma))
    g = (g / g.sum()).to(device=device, dtype=dtype)
    return g


def ssim(pred: torch.Tensor, target: torch.Tensor, size: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """Mean SSIM of images [H, W, C] in [0, 1] (Gaussian window, constants of Wang et al.)."""
    c = pred.shape[-1]
    x = pred.permute(2, 0, 1)[None]
    y = target.permute(2, 0, 1)[None]
    g = _gauss_window(size, sigma, pred.device, pred.dtype)
    wx = g.view(1, 1, 1, size).expand(c, 1, 1, size)
    wy = g.view(1, 1, size, 1).expand(c, 1, size, 1)

    def blur(t):
        t = F.conv2d(t, wx, padding=(0, size // 2), groups=c)
        return F.conv2d(t, wy, padding=(size // 2, 0), groups=c)

    mx, my = blur(x), blur(y)
    sxx, syy, sxy = blur(x * x) - mx * mx, blur(y * y) - my * my, blur(x * y) - mx * my
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    return s.mean()


def dssim(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return 1.0 - ssim(pred, target)


class Lpips(nn.Module):
    """LPIPS with the AlexNet backbone (Zhang et al. 2018), from user-supplied weights.
    Input images [H, W, 3] in [0, 1]; output the distance (a scalar tensor)."""

    CHANNELS = (64, 192, 384, 256, 256)
    _TAPS = (1, 4, 7, 9, 11)  # indices after the ReLUs in torchvision's alexnet.features

    def __init__(self):
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(3, 64, 11, 4, 2), nn.ReLU(), nn.MaxPool2d(3, 2),
            nn.Conv2d(64, 192, 5, padding=2), nn.ReLU(), nn.MaxPool2d(3, 2),
            nn.Conv2d(192, 384, 3, padding=1), nn.ReLU(),
            nn.Conv2d(384, 256, 3, padding=1), nn.ReLU(),
            nn.Conv2d(256, 256, 3, padding=1), nn.ReLU())
        self.lins = nn.ModuleList(nn.Conv2d(c, 1, 1, bias=False) for c in self.CHANNELS)
        self.register_buffer("shift", torch.tensor([-0.030, -0.088, -0.188]).view(1, 3, 1, 1))
        self.register_buffer("scale", torch.tensor([0.458, 0.448, 0.450]).view(1, 3, 1, 1))
        self.requires_grad_(False)

    @staticmethod
    def load(paths: list[str | os.PathLike]) -> Lpips:
        """paths: files holding `features.*` (torchvision alexnet) and `lin{k}.model.1.weight`."""
        model = Lpips()
        state = {}
        for path in paths:
            try:
                state.update(torch.load(path, map_location="cpu", weights_only=True))
            except (OSError, RuntimeError) as exc:
                raise PdgsError(f"{path}: cannot load LPIPS weights ({exc})") from None
        mapped = {}
        for k, v in state.items():
            if k.startswith("features."):
                mapped[k] = v
            elif k.startswith("lin") and k.endswith(".model.1.weight"):
                mapped[f"lins.{int(k[3])}.weight"] = v
        missing = [k for k in model.state_dict() if k not in mapped and k not in ("shift", "scale")]
        if missing:
            raise PdgsError(f"LPIPS weights lack {len(missing)} tensors, e.g. {missing[0]}")
        model.load_state_dict({**model.state_dict(), **mapped})
        return model

    def _taps(self, x):
        out = []
        for i, layer in enumerate(self.features):
            x = layer(x)
            if i in self._TAPS:
                out.append(x / (x.norm(dim=1, keepdim=True) + 1e-10))
        return out

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        def prep(img):
            return ((img.permute(2, 0, 1)[None] * 2 - 1) - self.shift) / self.scale

        total = pred.new_zeros(())
        for lin, a, b in zip(self.lins, self._taps(prep(pred)), self._taps(prep(target)), strict=True):
            total = total + lin((a - b) ** 2).mean()
        return total


def project_points(points: torch.Tensor, pose: torch.Tensor, fx: float, fy: float, cx: float,
                   cy: float) -> torch.Tensor:
    """points [..., P, 3] head coordinates, pose [..., 4, 4] head->camera -> pixels [..., P, 2]."""
    pose = pose.to(points.dtype)
    cam = torch.einsum("...ij,...pj->...pi", pose[..., :3, :3], points) + pose[..., None, :3, 3]
    return torch.stack([fx * cam[..., 0] / cam[..., 2] + cx, fy * cam[..., 1] / cam[..., 2] + cy], -1)


def lip_landmark_loss(lip_vertices_head: torch.Tensor, pose: torch.Tensor, fx: float, fy: float, cx: float,
                      cy: float, landmarks: torch.Tensor, size: int,
                      weights: torch.Tensor | None = None) -> torch.Tensor:
    """Deformed lip vertices [..., L, 3] (head coordinates) projected with the frames' cameras
    (pose [..., 4, 4] head->camera, intrinsics) against detected 2D lip landmarks [..., L, 2] in
    pixels: mean point distance divided by the image size (so the weight holds at any resolution).
    With per-frame `weights` [B] (inputs [B, L, ...]) the frames' means are averaged with them."""
    uv = project_points(lip_vertices_head, pose, fx, fy, cx, cy)
    dist = (uv - landmarks.to(uv.dtype)).norm(dim=-1)
    if weights is None:
        return dist.mean() / size
    return weighted_mean(dist.mean(-1), weights) / size


# Upper / lower inner-lip vertex pairs of mediapipe's mesh, from the right corner to the left
# (the corners 78 and 308 themselves are shared by both lips).
INNER_LIP_PAIRS = ((191, 95), (80, 88), (81, 178), (82, 87), (13, 14), (312, 317), (311, 402), (310, 318),
                   (415, 324))


def closure_frame_weights(tokens, bilabial_ids, pause_ids, bilabial_weight: float, pause_weight: float,
                          widen: int = 1):
    """Per-frame weights [T] (numpy float32) of the motion losses: 1, plus `bilabial_weight` on the
    frames of a /p b m/ token and `widen` frames on each side of them (a closure lasts 1-3 frames and
    the aligner is off by a frame or two), plus `pause_weight` on SIL / SP frames. Regression to the
    mean fills in exactly these frames (closed lips open, pauses ajar); the weights keep them."""
    import numpy as np

    tok = np.asarray(tokens).reshape(-1)
    bil = np.isin(tok, np.asarray(bilabial_ids))
    near = bil.copy()
    for k in range(1, widen + 1):
        near[k:] |= bil[:-k]
        near[:-k] |= bil[k:]
    w = 1.0 + bilabial_weight * near + pause_weight * (np.isin(tok, np.asarray(pause_ids)) & ~near)
    return w.astype(np.float32)


def frame_draw_probabilities(blink, frames, blink_share: float, lip_gap=None, lip_share: float = 0.0,
                             closed: float = BLINK_CLOSED, lips_closed: float = LIPS_CLOSED):
    """The probability [len(frames)] (numpy float64, summing to 1) of drawing each of the training
    `frames` for an image step. The closed-lid frames (the blink track [T] at least `closed`: 46 of
    the 684 training frames of the Obama clip, and the worst rendered) and the closed-lip frames (the
    tracked lip gap [T], gap over mouth width, below `lips_closed`: 97 of those 684) are drawn as
    often as makes each group `blink_share` / `lip_share` of the draws, never less often than the
    other frames (`share_weights`: a speaker's own share of closed lids ranges 7-18 % over the
    shipped clips, of closed lips 7-40 %). None when both shares are 0 or no weight is needed: the
    uniform draw."""
    import numpy as np

    check_draw_settings(blink_share, lip_share)
    if lip_share > 0 and lip_gap is None:
        raise ValueError("closed_lip_frame_share needs the tracked lip gap")
    lids, lips = closed_masks(blink, frames, closed, lip_gap, lips_closed)
    if lips is None:
        lips = np.zeros(len(lids), bool)
    blink_weight, lip_weight = share_weights(lids, lips, blink_share, lip_share)
    if blink_weight == 0 and lip_weight == 0:
        return None
    w = 1.0 + blink_weight * lids + lip_weight * lips
    return w / w.sum()


def closed_masks(blink, frames, closed: float = BLINK_CLOSED, lip_gap=None, lips_closed: float = LIPS_CLOSED):
    """(closed lids [len(frames)] bool: the blink track [T] at least `closed`, closed lips [len(frames)]
    bool: the tracked lip gap [T] below `lips_closed`, or None without the gap) of the training frames."""
    import numpy as np

    frames = np.asarray(frames)
    lids = np.asarray(blink, np.float64)[frames] >= closed
    lips = None if lip_gap is None else np.asarray(lip_gap, np.float64)[frames] < lips_closed
    return lids, lips


def share_weights(lids, lips, lid_share: float, lip_share: float, rounds: int = 200) -> tuple[float, float]:
    """The extra draw weights (lid, lip) under which the frames of the masks lids [N] and lips [N]
    (bool; they may overlap) take lid_share and lip_share of the draws (a share of 0: weight 0).
    Each round solves one group's weight with the other's fixed (its frames
    weigh n (1 + w) + overlap against the rest); a group already above its share gets 0. A mask
    with no frame gets 0."""
    import numpy as np

    lids, lips = np.asarray(lids, bool), np.asarray(lips, bool)
    w = {"lid": 0.0, "lip": 0.0}
    groups = [(k, m, o, s) for k, m, o, s in (("lid", lids, lips, lid_share), ("lip", lips, lids, lip_share)) if s > 0]
    other_key = {"lid": "lip", "lip": "lid"}
    for _ in range(rounds):
        before = dict(w)
        for key, mask, other, share in groups:
            if not mask.any():
                w[key] = 0.0
                continue
            base = 1.0 + w[other_key[key]] * other  # each frame's weight without this group's extra
            inside, outside = base[mask].sum(), base[~mask].sum()
            # share = (inside + w n) / (inside + w n + outside), solved for w
            w[key] = max(0.0, (share * (inside + outside) - inside) / (mask.sum() * (1.0 - share)))
        if all(abs(w[k] - before[k]) < 1e-9 for k in w):
            break
    return w["lid"], w["lip"]


def draw_shares(probabilities, blink, frames, closed: float = BLINK_CLOSED, lip_gap=None,
                lips_closed: float = LIPS_CLOSED) -> dict:
    """What the image steps see: {"lids": (frames, share of the draws), "lips": (...)} of the training
    frames with closed lids / closed lips under `probabilities` (None: uniform); "lips" only with the
    lip gap. For pdgs-train's log line."""
    import numpy as np

    lids, lips = closed_masks(blink, frames, closed, lip_gap, lips_closed)
    p = np.full(len(lids), 1.0 / len(lids)) if probabilities is None else np.asarray(probabilities)
    masks = {"lids": lids} if lips is None else {"lids": lids, "lips": lips}
    return {k: (int(m.sum()), float(p[m].sum())) for k, m in masks.items()}


def weighted_mean(per_frame: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    """sum(w * x) / sum(w) over a batch [B] (the plain mean without weights)."""
    if weights is None:
        return per_frame.mean()
    w = weights.to(per_frame.dtype)
    return (w * per_frame).sum() / w.sum().clamp_min(1e-12)


def lip_gap_loss(pred_vertices: torch.Tensor, tracked_vertices: torch.Tensor,
                 weights: torch.Tensor | None = None, pairs=INNER_LIP_PAIRS) -> torch.Tensor:
    """The inner-lip gap term, cm: predicted vertices [B, V, 3] (head coordinates, metres) against the
    tracked ones [B, V, 3], on the upper-minus-lower offset of each inner-lip pair: mean over pairs of
    |(u - l)_pred - (u - l)_tracked| per frame, then the `weights` [B] mean over frames. The offset
    (not its length) keeps a gradient at a full closure, where the distance has none."""
    up = torch.as_tensor([p[0] for p in pairs], device=pred_vertices.device)
    lo = torch.as_tensor([p[1] for p in pairs], device=pred_vertices.device)
    gp = pred_vertices[:, up] - pred_vertices[:, lo]
    gt = tracked_vertices[:, up] - tracked_vertices[:, lo]
    return weighted_mean((gp - gt).norm(dim=-1).mean(1), weights) * 100.0
