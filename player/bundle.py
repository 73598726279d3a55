"""Reading an avatar bundle (docs/bundle-format.md): the manifest and every file checked against
its size and sha256 (pdgs.bundle_format, shared with the export), the Gaussians, binding, tracks
and plate, and the deform stage's canonical head-space values, computed once at load."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdgs.bundle_format import MANIFEST, is_bundle, read_manifest, verify_files  # noqa: F401  (is_bundle: for callers)
from pdgs.camera import Camera
from pdgs.errors import FormatError
from pdgs.gaussians import GaussianCloud
from pdgs.groups import FACE, GROUPS
from pdgs.player.posing import canonical_head_space
from pdgs.torso_motion import as_motion, identity_track


@dataclass
class Bundle:
    """A loaded bundle. N Gaussians, V mesh vertices, T_track tracked frames, plate H x W."""

    root: Path
    manifest: dict
    cloud: GaussianCloud           # at the reference pose, camera space
    group: np.ndarray              # [N] uint8: 0 static, 1 rigid head, 2 face
    bind_vertices: np.ndarray      # [N, 3] int32
    bind_weights: np.ndarray       # [N, 3] float32
    follow: np.ndarray             # [N] float32 in [0, 1]: how far a static Gaussian follows the head
    canonical_means: np.ndarray    # [N, 3] float32: head space for groups 1-2, camera space for 0
    canonical_quats: np.ndarray    # [N, 4] float32 (w, x, y, z), same spaces
    head_pose: np.ndarray          # [T_track, 4, 4] float32 head -> camera
    blink: np.ndarray              # [T_track] float32 in [0, 1]
    torso_motion: np.ndarray       # [T_track, 3, 4] float32: the torso's camera-space [A | s] since the reference frame
    train_frames: tuple[int, int]  # [first, end) of the training split within the tracks
    rest_face: np.ndarray          # [V, 3] float32: the deformation of the speaker's pause face (pdgs.pauses)
    rest_mask: np.ndarray          # [V] float32 in [0, 1]: how far each vertex rests in pauses
    blink_shape: np.ndarray        # [V, 3] float32: the deformation per unit of blink, added x (blink_t - blink_mean)
    motion_gain: np.ndarray        # [V] float32 in [0, 1]: the factor on the model's deformation about motion_mean
    motion_mean: np.ndarray        # [V, 3] float32: the training split's mean tracked deformation
    blink_mean: float              # the training frames' mean blink, where the motion model's eyelids are
    reference_pose: np.ndarray     # [4, 4] float64
    background: np.ndarray         # [H, W, 3] float32 in [0, 1]
    camera: Camera                 # identity extrinsics, black background
    silence_face: np.ndarray | None = None  # [V, 3] float32: the face of the speaker's silences of 1 s+ (pdgs.pauses)

    @property
    def fps(self) -> float:
        return float(self.manifest["fps"])

    @property
    def num_vertices(self) -> int:
        return int(self.manifest["num_vertices"])

    @property
    def motion_path(self) -> Path:
        return self.root / "motion.onnx"

    @property
    def receptive_field(self) -> int:
        """Frames of context the motion model sees, as the export read it off the model."""
        return int(self.manifest["motion"]["receptive_field"])

    @property
    def lookahead(self) -> int:
        """Future frames one motion output depends on (symmetric models: receptive_field // 2)."""
        return int(self.manifest["motion"].get("lookahead", self.receptive_field // 2))

    @property
    def phoneme_lookahead(self) -> int:
        """Future frames of phoneme tokens one motion output depends on (at most `lookahead`)."""
        return int(self.manifest["motion"].get("phoneme_lookahead", self.lookahead))

    @property
    def history(self) -> int:
        """Past frames one motion output depends on."""
        return int(self.manifest["motion"].get("history", self.receptive_field // 2))


def _npz(path: Path, keys: dict[str, tuple]) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in keys if k in z}
    except (OSError, ValueError) as exc:
        raise FormatError(f"{path}: unreadable npz ({exc})") from None
    for key, shape in keys.items():
        if key not in out:
            raise FormatError(f"{path}: no array {key!r}")
        a = out[key]
        if a.ndim != len(shape) or any(s is not None and a.shape[i] != s for i, s in enumerate(shape)):
            raise FormatError(f"{path}: {key} has shape {a.shape}, expected {shape}")
    return out


def _follow(path: Path, n: int) -> np.ndarray:
    """binding.npz's optional `follow` [N] (a bundle of before has none: nothing follows)."""
    with np.load(path, allow_pickle=False) as z:
        if "follow" not in z:
            return np.zeros(n, np.float32)
        f = z["follow"].astype(np.float32)
    if f.shape != (n,) or not np.all((f >= 0) & (f <= 1)):
        raise FormatError(f"{path}: follow must be [{n}] values in [0, 1], got shape {f.shape}")
    return f


def _check_no_torso_pose(path: Path) -> None:
    """binding.npz's `torso_pose`, a torso pose field (tried and taken out: docs/design-notes.md):
    all zeros it moved nothing and is ignored; any other value would play the collar otherwise than
    the run trained it, so it is refused."""
    with np.load(path, allow_pickle=False) as z:
        if "torso_pose" in z and np.any(z["torso_pose"]):
            raise FormatError(f"{path}: torso_pose is nonzero; the torso pose field is no longer supported")


def _face_extras(path: Path, v: int) -> tuple[np.ndarray, ...]:
    """tracks.npz's optional `rest_face` [V, 3], `rest_mask` [V], `blink_shape` [V, 3],
    `blink_mean` [], `motion_gain` [V] and `motion_mean` [V, 3] -> (rest_face, rest_mask,
    blink_shape, blink_mean, motion_gain, motion_mean) (a bundle of before has none: every vertex
    rests at the closed-lip neutral, blinks are the model's own, the model's deformation is shown
    whole: ones and zeros)."""
    with np.load(path, allow_pickle=False) as z:
        face = z["rest_face"].astype(np.float32) if "rest_face" in z else np.zeros((v, 3), np.float32)
        mask = z["rest_mask"].astype(np.float32) if "rest_mask" in z else np.ones(v, np.float32)
        blink = z["blink_shape"].astype(np.float32) if "blink_shape" in z else np.zeros((v, 3), np.float32)
        mean = z["blink_mean"] if "blink_mean" in z else np.zeros((), np.float32)
        gain = z["motion_gain"].astype(np.float32) if "motion_gain" in z else np.ones(v, np.float32)
        centre = z["motion_mean"].astype(np.float32) if "motion_mean" in z else np.zeros((v, 3), np.float32)
    for name, a in (("rest_face", face), ("blink_shape", blink), ("motion_mean", centre)):
        if a.shape != (v, 3) or not np.all(np.isfinite(a)):
            raise FormatError(f"{path}: {name} must be [{v}, 3] finite values, got shape {a.shape}")
    for name, a in (("rest_mask", mask), ("motion_gain", gain)):
        if a.shape != (v,) or not np.all((a >= 0) & (a <= 1)):
            raise FormatError(f"{path}: {name} must be [{v}] values in [0, 1], got shape {a.shape}")
    if mean.shape != () or not 0 <= float(mean) <= 1:
        raise FormatError(f"{path}: blink_mean must be one value in [0, 1], got shape {mean.shape}")
    return face, mask, blink, float(mean), gain, centre


def _silence_face(path: Path, v: int) -> np.ndarray | None:
    """tracks.npz's optional `silence_face` [V, 3] (the speaker's face in silences of a second or
    more, pdgs.pauses); None where the training video had none: the pause face is held there too."""
    with np.load(path, allow_pickle=False) as z:
        if "silence_face" not in z:
            return None
        face = z["silence_face"].astype(np.float32)
    if face.shape != (v, 3) or not np.all(np.isfinite(face)):
        raise FormatError(f"{path}: silence_face must be [{v}, 3] finite values, got shape {face.shape}")
    return face


def _torso_motion(path: Path, t: int) -> np.ndarray:
    """tracks.npz's optional `torso_motion` [T_track, 3, 4] (a bundle of before: its `torso_shift`
    [T_track, 3], a translation; neither: the identity, the torso holds still)."""
    with np.load(path, allow_pickle=False) as z:
        if "torso_motion" in z:
            key, motion = "torso_motion", z["torso_motion"].astype(np.float32)
            want = (t, 3, 4)
        elif "torso_shift" in z:
            key, motion = "torso_shift", z["torso_shift"].astype(np.float32)
            want = (t, 3)
        else:
            return identity_track(t)
    if motion.shape != want or not np.all(np.isfinite(motion)):
        raise FormatError(f"{path}: {key} must be [{', '.join(map(str, want))}] finite values, "
                          f"got shape {motion.shape}")
    return as_motion(motion).astype(np.float32)


def _camera(manifest: dict) -> Camera:
    c = manifest["camera"]
    try:
        return Camera(int(c["width"]), int(c["height"]), float(c["fx"]), float(c["fy"]), float(c["cx"]),
                      float(c["cy"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise FormatError(f"bundle camera is invalid ({exc})") from None


def _read_png(path: Path, width: int, height: int) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FormatError(f"{path}: unreadable PNG")
    if img.shape[:2] != (height, width):
        raise FormatError(f"{path}: {img.shape[1]}x{img.shape[0]}, the camera is {width}x{height}")
    return img[..., ::-1].astype(np.float32) / 255.0


def load_bundle(path: str | Path, verify: bool = True) -> Bundle:
    """Load and check a bundle folder; FormatError (one line naming the file) when anything is off."""
    from pdgs.ply import read_ply

    root = Path(path)
    manifest = read_manifest(root)
    if verify:
        verify_files(root, manifest)
    n, v = int(manifest["num_gaussians"]), int(manifest["num_vertices"])
    ply = root / "avatar.ply"
    try:
        cloud = read_ply(ply)
    except FormatError:
        raise
    except (OSError, ValueError) as exc:
        raise FormatError(f"{ply}: unreadable PLY ({exc})") from None
    if len(cloud) != n:
        raise FormatError(f"{ply}: {len(cloud)} Gaussians, the manifest says {n}")
    binding = _npz(root / "binding.npz", {"group": (n,), "bind_vertices": (n, 3), "bind_weights": (n, 3)})
    group = binding["group"].astype(np.uint8)
    verts = binding["bind_vertices"].astype(np.int64)
    if not np.all(np.isin(group, list(GROUPS.values()))):
        raise FormatError(f"{root / 'binding.npz'}: group values must be {sorted(GROUPS.values())} "
                          f"({', '.join(f'{v} {k.lower()}' for k, v in GROUPS.items())})")
    face = group == FACE
    if np.any(face) and (verts[face].min() < 0 or verts[face].max() >= v):
        raise FormatError(f"{root / 'binding.npz'}: bind_vertices outside [0, {v})")
    follow = _follow(root / "binding.npz", n)
    _check_no_torso_pose(root / "binding.npz")
    tracks = _npz(root / "tracks.npz", {"head_pose": (None, 4, 4), "blink": (None,), "train_frames": (2,)})
    head_pose = tracks["head_pose"].astype(np.float32)
    blink = tracks["blink"].astype(np.float32)
    first, end = (int(x) for x in tracks["train_frames"])
    if len(blink) != len(head_pose) or not (0 <= first < end <= len(head_pose)):
        raise FormatError(f"{root / 'tracks.npz'}: inconsistent tracks (train_frames {first}..{end} of "
                          f"{len(head_pose)} poses, {len(blink)} blinks)")
    rest_face, rest_mask, blink_shape, blink_mean, motion_gain, motion_mean = _face_extras(root / "tracks.npz", v)
    torso_motion = _torso_motion(root / "tracks.npz", len(head_pose))
    reference = np.asarray(manifest["reference_pose"], np.float64)
    if reference.shape != (4, 4) or not np.all(np.isfinite(reference)):
        raise FormatError(f"{root / MANIFEST}: reference_pose must be a finite 4x4 matrix")
    camera = _camera(manifest)
    background = _read_png(root / "background.png", camera.width, camera.height)
    canon_means, canon_quats = canonical_head_space(cloud.means, cloud.quats, group, reference)
    return Bundle(root=root, manifest=manifest, cloud=cloud, group=group,
                  bind_vertices=verts.astype(np.int32), bind_weights=binding["bind_weights"].astype(np.float32),
                  follow=follow, canonical_means=canon_means, canonical_quats=canon_quats, head_pose=head_pose,
                  blink=blink, torso_motion=torso_motion,
                  train_frames=(first, end), rest_face=rest_face, rest_mask=rest_mask, blink_shape=blink_shape,
                  blink_mean=blink_mean, motion_gain=motion_gain, motion_mean=motion_mean,
                  reference_pose=reference, background=background, camera=camera,
                  silence_face=_silence_face(root / "tracks.npz", v))
