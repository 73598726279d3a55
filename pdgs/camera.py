"""Pinhole cameras in the OpenCV convention (x right, y down, z forward; pixel (i, j) centred at
(i, j); u = fx X / Z + cx), and their JSON file format (docs/camera-format.md)."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pdgs.atomic import atomic_write_text
from pdgs.errors import FormatError

_KEYS = ("width", "height", "fx", "fy", "cx", "cy", "world_to_camera")


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    world_to_camera: np.ndarray = field(default_factory=lambda: np.eye(4))  # [4, 4] float64
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        w2c = np.asarray(self.world_to_camera, dtype=np.float64)
        if w2c.shape != (4, 4):
            raise FormatError(f"camera world_to_camera must be 4x4, got shape {w2c.shape}")
        if not np.all(np.isfinite(w2c)):
            raise FormatError("camera world_to_camera has non-finite entries")
        if abs(np.linalg.det(w2c[:3, :3])) < 1e-9 or np.any(w2c[3] != [0, 0, 0, 1]):
            raise FormatError("camera world_to_camera is singular or not an affine [R t; 0 0 0 1] matrix")
        object.__setattr__(self, "world_to_camera", w2c)
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise FormatError(f"camera size {self.width}x{self.height} is not positive")
        for name in ("fx", "fy"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise FormatError(f"camera {name} must be a positive number, got {value}")
        if not (math.isfinite(float(self.cx)) and math.isfinite(float(self.cy))):
            raise FormatError("camera cx, cy must be finite")
        bg = tuple(float(v) for v in self.background)
        if len(bg) != 3:
            raise FormatError(f"camera background must be [r, g, b], got {self.background}")
        object.__setattr__(self, "background", bg)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @property
    def rotation(self) -> np.ndarray:  # [3, 3] world -> camera
        return self.world_to_camera[:3, :3]

    @property
    def translation(self) -> np.ndarray:  # [3]
        return self.world_to_camera[:3, 3]

    @property
    def center(self) -> np.ndarray:  # [3] camera centre in world coordinates
        return -np.linalg.solve(self.rotation, self.translation)

    @property
    def tan_half_fov(self) -> tuple[float, float]:
        """tan(fov/2) as the reference rasterizer derives it from the focal length."""
        return self.width / (2.0 * self.fx), self.height / (2.0 * self.fy)

    def to_dict(self) -> dict:
        return {
            "width": self.width, "height": self.height, "fx": float(self.fx), "fy": float(self.fy),
            "cx": float(self.cx), "cy": float(self.cy),
            "world_to_camera": self.world_to_camera.tolist(), "background": list(self.background),
        }

    @staticmethod
    def from_dict(d: dict, source: str = "camera") -> Camera:
        if not isinstance(d, dict):
            raise FormatError(f"{source}: a camera is a JSON object with keys {', '.join(_KEYS)}")
        missing = [k for k in _KEYS if k not in d]
        if missing:
            raise FormatError(f"{source}: camera lacks the keys {', '.join(missing)}")
        unknown = sorted(set(d) - set(_KEYS) - {"background"})
        if unknown:
            raise FormatError(f"{source}: unknown camera keys {', '.join(unknown)}")
        try:
            w2c = np.asarray(d["world_to_camera"], dtype=np.float64)
            return Camera(
                width=int(d["width"]), height=int(d["height"]), fx=float(d["fx"]), fy=float(d["fy"]),
                cx=float(d["cx"]), cy=float(d["cy"]), world_to_camera=w2c,
                background=tuple(d.get("background", (0.0, 0.0, 0.0))),
            )
        except FormatError as exc:
            raise FormatError(f"{source}: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise FormatError(f"{source}: malformed camera value ({exc})") from None

    def with_size(self, width: int, height: int) -> Camera:
        """The same view at another resolution (intrinsics scaled)."""
        sx, sy = width / self.width, height / self.height
        return Camera(width, height, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                      (self.cy + 0.5) * sy - 0.5, self.world_to_camera, self.background)


def load_camera(path: str | os.PathLike) -> Camera:
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except OSError as exc:
        raise FormatError(f"{path}: cannot read camera file ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise FormatError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    return Camera.from_dict(d, str(path))


def save_camera(path: str | os.PathLike, camera: Camera) -> None:
    atomic_write_text(path, json.dumps(camera.to_dict(), indent=2) + "\n")


def look_at(eye, target, up=(0.0, -1.0, 0.0)) -> np.ndarray:
    """World-to-camera matrix [4, 4] of an OpenCV camera at `eye` looking at `target`
    (`up` is the world direction that appears at the top of the image)."""
    eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(-up, z)  # image right
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: up is parallel to the view direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image down
    r = np.stack([x, y, z])
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = -r @ eye
    return m


def orbit_cameras(center, radius: float, count: int, width: int, height: int, fov_deg: float = 40.0,
                  elevation_deg: float = 0.0, background=(0.0, 0.0, 0.0), up=(0.0, -1.0, 0.0),
                  start_dir=(0.0, 0.0, -1.0)) -> list[Camera]:
    """`count` cameras on a horizontal circle around `center`, starting at center + radius*start_dir."""
    center = np.asarray(center, np.float64)
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    d0 = np.asarray(start_dir, np.float64)
    d0 = d0 - up * (d0 @ up)
    d0 /= np.linalg.norm(d0)
    side = np.cross(up, d0)
    f = 0.5 * width / math.tan(math.radians(fov_deg) / 2)
    el = math.radians(elevation_deg)
    cams = []
    for i in range(count):
        a = 2 * math.pi * i / count
        d = math.cos(el) * (math.cos(a) * d0 + math.sin(a) * side) + math.sin(el) * up
        eye = center + radius * d
        cams.append(Camera(width, height, f, f, width / 2, height / 2, look_at(eye, center, up), background))
    return cams
