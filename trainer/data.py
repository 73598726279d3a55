"""The training view of a prepared dataset: frames and masks at the training resolution (cached
as uint8), the render camera, poses, tracked mesh motion, lip landmarks and the motion
generator's input windows, as tensors."""

from __future__ import annotations

import numpy as np
import torch

from pdgs.camera import Camera
from pdgs.errors import PdgsError
from pdgs.pixels import resize_square
from pdgs.trainer.prepare.dataset import Dataset


class TrainingData:
    """Frames resized to `resolution`; everything else as tensors on `device`.

    camera: intrinsics at the training resolution, identity extrinsics (the avatar is posed into
    camera space). poses [T, 4, 4] head->camera. residuals [T, V, 3] tracked mesh motion (m).
    lips [T, L, 2] lip landmarks in training-resolution pixels; lip_ids [L].
    audio [T, F] flattened features; phonemes [T] int64; blink [T].
    """

    def __init__(self, ds: Dataset, resolution: int, device=None):
        self.ds, self.res, self.device = ds, int(resolution), device
        if len(ds.train_ids) == 0 or len(ds.test_ids) == 0:
            raise PdgsError(f"{ds.root}: the split has no train or no test frames ({ds.split})")
        s = self.res / ds.size
        self.camera = Camera(ds.size, ds.size, ds.fx, ds.fy, ds.cx, ds.cy).with_size(self.res, self.res)

        def t(a, dtype=torch.float32):
            return torch.as_tensor(np.array(a), dtype=dtype, device=device)

        self.poses = t(ds.head_pose)
        self.residuals = t(ds.residuals)
        self.neutral = t(ds.neutral)
        self.lips = t(np.asarray(ds.lip_landmarks, np.float64) * s + (s - 1) / 2)  # pixel-centre rescale
        self.lip_ids = t(ds.lip_vertex_ids, torch.int64)
        self.audio = t(np.asarray(ds.features).reshape(ds.n_frames, -1))
        self.phonemes = t(ds.phone_tokens, torch.int64)
        self.blink = t(ds.blink)
        self.articulation_ids = t(ds.articulation_ids, torch.int64)
        self.basis = t(ds.basis)
        self.plate = t(resize_square(ds.background(), self.res) / 255.0)
        self.train_ids = np.asarray(ds.train_ids)
        self.test_ids = np.asarray(ds.test_ids)
        self._frames: dict[int, np.ndarray] = {}
        self._masks: dict[int, np.ndarray] = {}

    def frame(self, t: int) -> torch.Tensor:
        """[R, R, 3] float in [0, 1]."""
        if t not in self._frames:
            self._frames[t] = resize_square(self.ds.frame(t), self.res)
        return torch.as_tensor(self._frames[t], device=self.device).float() / 255.0

    def person_mask(self, t: int) -> torch.Tensor:
        """[R, R] float in [0, 1]."""
        if t not in self._masks:
            self._masks[t] = resize_square(self.ds.mask("person", t), self.res)
        return torch.as_tensor(self._masks[t], device=self.device).float() / 255.0

    def windows(self, centres: np.ndarray, radius: int, lo: int, hi: int):
        """Motion inputs around each centre frame, clamped to frames [lo, hi):
        -> audio [B, 2r+1, F], phonemes [B, 2r+1], blink [B, 2r+1]."""
        offs = np.arange(-radius, radius + 1)
        idx = torch.as_tensor(np.clip(np.asarray(centres)[:, None] + offs[None], lo, hi - 1), device=self.device)
        return self.audio[idx], self.phonemes[idx], self.blink[idx]

    def feature_stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        a = self.audio[torch.as_tensor(self.train_ids, device=self.device)]
        return a.mean(0), a.std(0).clamp_min(1e-3)
