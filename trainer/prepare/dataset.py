"""Reading a prepared dataset (docs/dataset-format.md): the manifest, memory-mapped per-frame arrays,
frames and masks on demand, and the per-frame cameras the trainer renders with. Torch-free."""

from __future__ import annotations

import json
import os
from functools import cached_property
from pathlib import Path

import numpy as np

from pdgs.camera import Camera
from pdgs.errors import FormatError

# 2: the crop (box, mode, padding, face share) in dataset.json
# 3: closures kept: landmarks keep the tracked lips and eyelids (only the head's motion and the slow
#    points are smoothed); the neutral is the speaker's rest face (closed-lip pause frames)
FORMAT_VERSION = 3
MASK_KINDS = ("person", "face", "mouth")


class Dataset:
    """A prepared dataset folder. Arrays are loaded with mmap_mode='r' (read-only, paged in lazily)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        path = self.root / "dataset.json"
        try:
            self.manifest = json.loads(path.read_text())
        except OSError:
            raise FormatError(f"{self.root}: no dataset.json (not a prepared dataset, or preparation"
                              " did not finish)") from None
        except json.JSONDecodeError as exc:
            raise FormatError(f"{path}: not valid JSON ({exc.msg})") from None
        version = self.manifest.get("format_version")
        if version != FORMAT_VERSION:
            raise FormatError(f"{path}: format_version {version!r}, this code reads {FORMAT_VERSION}"
                              " (run pdgs-prepare again: it redoes only the stages that changed)")
        self.n_frames = int(self.manifest["n_frames"])
        self.size = int(self.manifest["size"])
        self.fps = float(self.manifest["fps"])
        intr = self.manifest["intrinsics"]
        self.fx, self.fy, self.cx, self.cy = (float(intr[k]) for k in ("fx", "fy", "cx", "cy"))

    def _npy(self, rel: str) -> np.ndarray:
        return np.load(self.root / rel, mmap_mode="r")

    # per-frame and static arrays (shapes in docs/dataset-format.md)
    landmarks = cached_property(lambda self: self._npy("track/landmarks.npy"))        # [T, 478, 3]
    detected = cached_property(lambda self: self._npy("track/detected.npy"))          # [T] bool
    head_pose = cached_property(lambda self: self._npy("face/head_pose.npy"))         # [T, 4, 4]
    neutral = cached_property(lambda self: self._npy("face/neutral.npy"))             # [478, 3]
    triangles = cached_property(lambda self: self._npy("face/triangles.npy"))         # [F, 3]
    residuals = cached_property(lambda self: self._npy("face/residuals.npy"))         # [T, 478, 3]
    basis = cached_property(lambda self: self._npy("face/basis.npy"))                 # [K, 478, 3]
    weights = cached_property(lambda self: self._npy("face/weights.npy"))             # [T, K]
    articulation_ids = cached_property(lambda self: self._npy("face/articulation_ids.npy"))
    blink = cached_property(lambda self: self._npy("face/blink.npy"))                 # [T]
    lip_landmarks = cached_property(lambda self: self._npy("lips/landmarks2d.npy"))   # [T, 40, 2]
    lip_vertex_ids = cached_property(lambda self: self._npy("lips/vertex_ids.npy"))   # [40]
    features = cached_property(lambda self: self._npy("features/audio_features.npy"))  # [T, 4, 81]
    phone_tokens = cached_property(lambda self: self._npy("phonemes/frame_tokens.npy"))  # [T] int16

    @cached_property
    def phone_intervals(self) -> list[tuple[float, float, str]]:
        d = json.loads((self.root / "phonemes" / "phonemes.json").read_text())
        return [tuple(x) for x in d["intervals"]]

    @cached_property
    def split(self) -> dict:
        return json.loads((self.root / "split.json").read_text())

    @property
    def train_ids(self) -> np.ndarray:
        return np.arange(*self.split["train"])

    @property
    def test_ids(self) -> np.ndarray:
        return np.arange(*self.split["test"])

    def camera(self, t: int) -> Camera:
        """The camera of frame t: fixed intrinsics, world_to_camera = head->camera pose of frame t
        (world coordinates are head coordinates)."""
        return Camera(self.size, self.size, self.fx, self.fy, self.cx, self.cy,
                      np.array(self.head_pose[t], np.float64))

    def cameras(self) -> list[Camera]:
        return [self.camera(t) for t in range(self.n_frames)]

    def mesh(self, t: int) -> np.ndarray:
        """Proxy mesh vertices of frame t in head coordinates: neutral + residual [478, 3]."""
        return np.asarray(self.neutral) + np.asarray(self.residuals[t])

    def project(self, t: int, vertices: np.ndarray | None = None) -> np.ndarray:
        """Pixels [N, 2] of head-coordinate vertices (default: frame t's mesh) through frame t's camera."""
        v = self.mesh(t) if vertices is None else np.asarray(vertices, np.float64)
        pose = np.asarray(self.head_pose[t])
        cam = v @ pose[:3, :3].T + pose[:3, 3]
        u = self.fx * cam[:, 0] / cam[:, 2] + self.cx
        return np.stack([u, self.fy * cam[:, 1] / cam[:, 2] + self.cy], 1)

    def frame_path(self, t: int) -> Path:
        return self.root / "frames" / f"{t:06d}.jpg"

    def frame(self, t: int) -> np.ndarray:
        """RGB uint8 [S, S, 3]."""
        import cv2
        img = cv2.imread(str(self.frame_path(t)), cv2.IMREAD_COLOR)
        if img is None:
            raise FormatError(f"{self.frame_path(t)}: missing or unreadable frame")
        return img[:, :, ::-1].copy()

    def mask(self, kind: str, t: int) -> np.ndarray:
        """uint8 [S, S], 255 inside; kind in person, face, mouth."""
        import cv2
        if kind not in MASK_KINDS:
            raise ValueError(f"mask kind must be one of {MASK_KINDS}")
        p = self.root / "masks" / kind / f"{t:06d}.png"
        m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise FormatError(f"{p}: missing or unreadable mask")
        return m

    def background(self) -> np.ndarray:
        import cv2
        return cv2.imread(str(self.root / "background.png"), cv2.IMREAD_COLOR)[:, :, ::-1].copy()

    def audio(self) -> np.ndarray:
        """16 kHz mono float32 [T * 640]."""
        import soundfile
        return soundfile.read(str(self.root / "audio.wav"), dtype="float32")[0]


def load_dataset(root: str | os.PathLike) -> Dataset:
    return Dataset(root)
