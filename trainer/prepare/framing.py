"""The crop of `pdgs-prepare`: one fixed square for the whole video, placed and sized from the face
found on a subsample of frames (`--crop auto`), the largest centred square (`full`) or the user's
box (`X,Y,SIZE`); and the warnings for a moving person or a moving camera (the method needs a
still camera). Boxes are in upright source pixels (after the rotation metadata is applied)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdgs.errors import PdgsError
from pdgs.timebase import FPS

# Framing (docs/dataset-format.md "Crop"). The face is measured forehead to chin between the
# mediapipe mesh points 10 and 152; the benchmark clips (HDTF, the CNN anchor) measure 0.52-0.64
# of their frame side this way, so a source at FRAMED_SHARE or more is already face-framed.
FACE_SHARE = 0.55       # target forehead-to-chin distance / crop side
FRAMED_SHARE = 0.50     # the largest square already gives the face this share: keep it
FACE_Y = 0.57           # the face centre's height in the crop, share of the side from the top
EDGE_MARGIN = 0.08      # the face mesh keeps this share of the side from the crop's edges...
# ...unless the frame ends there: then the crop reaches past the frame (edge-replicated padding)
DRIFT_SHARE = 0.15      # face centre farther than this share of the crop from its median: warning
#                         (talking-head clips that train well reach 0.08-0.12)
CHANGE_LEVEL = 24       # grey levels: a background pixel this far from the plate has changed...
CHANGE_SHARE = 0.05     # ...and a frame with this share of changed background is named (warning)

FOREHEAD, CHIN = 10, 152
MOUTH_CORNERS = (61, 291)
MAX_SAMPLES = 48        # frames looked at to place the crop (at least 12 frames = 0.48 s apart)
SAMPLE_SIDE = 1280      # their long side in pixels: a face of 1/10 of the frame stays > 100 px


def parse_crop(text: str) -> str | tuple[int, int, int]:
    """`auto`, `full` or `X,Y,SIZE` (integers, source pixels of the upright frame)."""
    text = str(text).strip().lower()
    if text in ("auto", "full"):
        return text
    parts = text.split(",")
    try:
        x, y, s = (int(p) for p in parts)
    except ValueError:
        raise PdgsError(f"--crop must be auto, full or X,Y,SIZE (integers), got {text!r}") from None
    if x < 0 or y < 0 or s < 16:
        raise PdgsError(f"--crop X,Y,SIZE needs X, Y >= 0 and SIZE >= 16, got {text!r}")
    return x, y, s


@dataclass(frozen=True)
class FaceSamples:
    """The face on a subsample of frames, in upright source pixels (N samples with a face)."""
    frames: np.ndarray   # [N] int: 25-fps frame index of each sample
    centre: np.ndarray   # [N, 2] float: midpoint of forehead (10) and chin (152)
    height: np.ndarray   # [N] float: forehead-to-chin distance
    extent: np.ndarray   # [N, 4] float: face mesh bounds (left, top, right, bottom)
    mouth: np.ndarray    # [N] float: mouth-corner distance (61-291)
    n_sampled: int = 0   # frames looked at, with or without a face

    def __len__(self) -> int:
        return len(self.frames)


def faces_from_landmarks(frames, landmarks, n_sampled: int | None = None) -> FaceSamples:
    """FaceSamples from mesh points [N, >=468, 2+] (pixels)."""
    lm = np.asarray(landmarks, np.float64)[:, :, :2]
    assert lm.ndim == 3 and len(lm) == len(frames), lm.shape
    top, chin = lm[:, FOREHEAD], lm[:, CHIN]
    mesh = lm[:, :468]
    extent = np.concatenate([mesh.min(1), mesh.max(1)], 1)
    return FaceSamples(np.asarray(frames, int).reshape(-1), (top + chin) / 2,
                       np.linalg.norm(top - chin, axis=1), extent,
                       np.linalg.norm(lm[:, MOUTH_CORNERS[0]] - lm[:, MOUTH_CORNERS[1]], axis=1),
                       len(frames) if n_sampled is None else n_sampled)


@dataclass(frozen=True)
class Crop:
    """A square (x0, y0, side) in upright source pixels; it may reach outside the frame by `pad`
    (left, top, right, bottom), which the decoder fills by replicating the frame's edge."""
    x0: int
    y0: int
    side: int
    mode: str                        # "auto", "full" or "user"
    pad: tuple[int, int, int, int] = (0, 0, 0, 0)
    face_share: float | None = None  # median forehead-to-chin distance / side, None without a face

    @property
    def box(self) -> tuple[int, int, int]:
        return self.x0, self.y0, self.side

    def as_dict(self) -> dict:
        return {"x0": self.x0, "y0": self.y0, "side": self.side, "mode": self.mode, "pad": list(self.pad),
                "face_share": None if self.face_share is None else round(self.face_share, 4)}


def _even(v: float) -> int:
    return int(math.floor(v / 2.0)) * 2


def _pad_of(x0: int, y0: int, side: int, w: int, h: int) -> tuple[int, int, int, int]:
    return max(0, -x0), max(0, -y0), max(0, x0 + side - w), max(0, y0 + side - h)


def _place(start: float, side: int, length: int, lo: float, hi: float) -> int:
    """The crop's start on one axis: `start` moved inside [0, length - side] as far as the face's
    extent [lo, hi] stays EDGE_MARGIN * side from the crop's edges; past that it stays and pads."""
    inside = float(np.clip(start, 0, max(0, length - side)))
    m = EDGE_MARGIN * side
    face_lo, face_hi = hi + m - side, lo - m  # starts that keep the face within the margins
    if face_lo <= face_hi:
        inside = float(np.clip(inside, min(face_lo, start), max(face_hi, start)))
    return _even(round(inside))


def full_crop(w: int, h: int, faces: FaceSamples | None = None) -> Crop:
    """The largest square, the whole frame when square, else centred on the median face centre
    (as far as the frame allows) or the frame's centre without a face."""
    side = _even(min(w, h))
    cx, cy = (np.median(faces.centre, 0) if faces is not None and len(faces) else (w / 2, h / 2))
    x0 = _even(np.clip(round(cx - side / 2), 0, w - side))
    y0 = _even(np.clip(round(cy - side / 2), 0, h - side))
    return Crop(x0, y0, side, "full", face_share=_share(faces, side))


def _share(faces: FaceSamples | None, side: int) -> float | None:
    return float(np.median(faces.height) / side) if faces is not None and len(faces) else None


def auto_crop(w: int, h: int, faces: FaceSamples) -> Crop:
    """Head-and-shoulders framing: the face (median forehead-to-chin) FACE_SHARE of the side, its
    centre at (1/2, FACE_Y) of the crop; a source already face-framed keeps its largest square."""
    if not len(faces):
        return full_crop(w, h, None)
    full = full_crop(w, h, faces)
    height = float(np.median(faces.height))
    if height / full.side >= FRAMED_SHARE:
        return Crop(full.x0, full.y0, full.side, "auto", face_share=full.face_share)
    side = max(16, _even(height / FACE_SHARE))
    cx, cy = np.median(faces.centre, 0)
    left, top = faces.extent[:, 0].min(), faces.extent[:, 1].min()
    right, bottom = faces.extent[:, 2].max(), faces.extent[:, 3].max()
    x0 = _place(cx - side / 2, side, w, left, right)
    y0 = _place(cy - FACE_Y * side, side, h, top, bottom)
    return Crop(x0, y0, side, "auto", _pad_of(x0, y0, side, w, h), height / side)


def user_crop(w: int, h: int, box: tuple[int, int, int], faces: FaceSamples | None = None) -> Crop:
    x0, y0, side = box
    if x0 + side > w or y0 + side > h:
        raise PdgsError(f"--crop {x0},{y0},{side} reaches outside the {w}x{h} frame (upright, after"
                        " rotation)")
    return Crop(x0, y0, side, "user", face_share=_share(faces, side))


def choose_crop(spec, w: int, h: int, faces: FaceSamples | None) -> Crop:
    """The crop for `--crop spec` (a parse_crop result) on a w x h upright frame."""
    if spec == "auto":
        return auto_crop(w, h, faces if faces is not None else faces_from_landmarks([], np.zeros((0, 478, 2))))
    if spec == "full":
        return full_crop(w, h, faces)
    return user_crop(w, h, spec, faces)


def _frames_text(frames) -> str:
    frames = [int(f) for f in frames]
    return ", ".join(map(str, frames[:10])) + (f" and {len(frames) - 10} more" if len(frames) > 10 else "")


def crop_warnings(crop: Crop, faces: FaceSamples | None, size: int) -> list[str]:
    """Upscaling, padding, no face, and a face that drifts (DRIFT_SHARE of the crop) or leaves it."""
    out = []
    if crop.side < size:
        out.append(f"crop: the {crop.side} px crop is upscaled x{size / crop.side:.2f} to --size {size}"
                   f" (the face is small in the source): a smaller --size keeps the source's detail")
    if any(crop.pad):
        out.append(f"crop: the head is near the frame's edge; {crop.pad} px (left, top, right, bottom)"
                   " of the crop lie outside the frame and are filled by repeating its edge")
    if faces is None:
        return out
    if not len(faces):
        out.append(f"crop: no face found in {faces.n_sampled} sampled frames; used the centred square")
        return out
    d = np.linalg.norm(faces.centre - np.median(faces.centre, 0), axis=1)
    far = faces.frames[d > DRIFT_SHARE * crop.side]
    if len(far):
        out.append(f"moving person or camera: the face centre moves more than {DRIFT_SHARE:.0%} of the"
                   f" crop ({DRIFT_SHARE * crop.side:.0f} px) from its usual place in frames"
                   f" {_frames_text(far)} (the method assumes a still camera and a steady head)")
    x0, y0, s = crop.box
    e = faces.extent
    out_of = faces.frames[(e[:, 0] < x0) | (e[:, 1] < y0) | (e[:, 2] > x0 + s) | (e[:, 3] > y0 + s)]
    if len(out_of):
        out.append(f"crop: the face leaves the crop in frames {_frames_text(out_of)}")
    return out


def background_motion(frames, person_masks, frame_ids, plate: np.ndarray) -> dict:
    """A moving camera (or changing light) seen in the background: per sampled frame, the share of
    its background pixels (outside the dilated person mask) that differ from the static plate by
    more than CHANGE_LEVEL grey levels; a frame whose share exceeds CHANGE_SHARE is named. A plain
    wall that moves shows no change, and smears no plate either. frames [N, S, S, 3] uint8 RGB,
    person_masks [N, S, S] uint8 (255 = person), plate [S, S, 3] uint8.
    Returns {"changed_frames": [...], "max_changed_share": float, "median_changed_share": float}."""
    import cv2
    size = plate.shape[0]
    kernel = np.ones((max(3, size // 16) | 1,) * 2, np.uint8)  # hair and hands blur the mask's edge
    ref = cv2.cvtColor(np.ascontiguousarray(plate), cv2.COLOR_RGB2GRAY).astype(np.int16)
    shares = []
    for f, m in zip(frames, person_masks, strict=True):
        bg = cv2.dilate((np.asarray(m) > 64).astype(np.uint8), kernel) == 0
        if bg.mean() < 0.02:  # the person fills the picture: nothing to compare
            shares.append(0.0)
            continue
        g = cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2GRAY).astype(np.int16)
        shares.append(float((np.abs(g - ref)[bg] > CHANGE_LEVEL).mean()))
    shares = np.asarray(shares)
    changed = [int(t) for t, v in zip(frame_ids, shares, strict=True) if v > CHANGE_SHARE]
    return {"changed_frames": changed, "max_changed_share": round(float(shares.max(initial=0.0)), 4),
            "median_changed_share": round(float(np.median(shares)) if len(shares) else 0.0, 4)}


def background_motion_warnings(motion: dict) -> list[str]:
    if not motion["changed_frames"]:
        return []
    return [f"moving camera or changing light: up to {motion['max_changed_share']:.0%} of the background"
            f" differs from the static plate in frames {_frames_text(motion['changed_frames'])} (the"
            " method assumes a still camera; the background plate will be blurred there)"]


class FaceFinder:
    """mediapipe face detection (full range) for the box, then the face mesh on a square around it:
    `find(rgb) -> [478, 2] pixels or None` (small faces in big frames are found too)."""

    def __init__(self):
        import mediapipe as mp
        self._det = mp.solutions.face_detection.FaceDetection(model_selection=1, min_detection_confidence=0.5)
        self._mesh = mp.solutions.face_mesh.FaceMesh(static_image_mode=True, max_num_faces=1,
                                                     refine_landmarks=True, min_detection_confidence=0.5)

    def find(self, rgb: np.ndarray) -> np.ndarray | None:
        import cv2
        h, w = rgb.shape[:2]
        res = self._det.process(rgb)
        if not res.detections:
            return None
        b = max((d.location_data.relative_bounding_box for d in res.detections),
                key=lambda b: b.width * b.height)
        cx, cy = (b.xmin + b.width / 2) * w, (b.ymin + b.height / 2) * h
        half = int(1.2 * max(b.width * w, b.height * h))
        x0, y0 = int(cx) - half, int(cy) - half
        region = cv2.copyMakeBorder(rgb, half, half, half, half, cv2.BORDER_REPLICATE)
        region = region[y0 + half: y0 + 3 * half, x0 + half: x0 + 3 * half]
        small = cv2.resize(region, (256, 256), interpolation=cv2.INTER_AREA)
        res = self._mesh.process(np.ascontiguousarray(small))
        if not res.multi_face_landmarks:
            return None
        a = np.array([(p.x, p.y) for p in res.multi_face_landmarks[0].landmark], np.float64)
        return a * (2 * half) + np.array([x0, y0]) - 0.5  # pixel centres at integers, as track.py

    def close(self):
        self._det.close()
        self._mesh.close()


def sample_faces(video: Path, info, max_seconds: float | None = None, fps: int = FPS) -> FaceSamples:
    """The face on up to MAX_SAMPLES evenly spaced frames (one decoding pass, reduced size)."""
    from pdgs.trainer.prepare import media
    dur = min(info.duration or 0.0, max_seconds or 1e9)
    step = max(12, math.ceil(dur * fps / MAX_SAMPLES))
    finder = FaceFinder()
    frames, lms, n = [], [], 0
    try:
        for i, (rgb, scale) in enumerate(media.sample_frames(video, info, f"{fps}/{step}", SAMPLE_SIDE,
                                                             max_seconds)):
            n += 1
            got = finder.find(rgb)
            if got is not None:
                frames.append(i * step)
                lms.append(got / scale)
    finally:
        finder.close()
    return faces_from_landmarks(frames, np.asarray(lms).reshape(-1, 478, 2), n)


def decide(video: Path, info, spec: str, size: int, max_seconds: float | None = None
           ) -> tuple[Crop, FaceSamples, list[str]]:
    """The crop for `--crop spec` on the probed video, the face samples it was placed from, and
    its warnings (upscaling, padding, no face, a face that moves)."""
    faces = sample_faces(video, info, max_seconds)
    crop = choose_crop(parse_crop(spec), info.width, info.height, faces)
    return crop, faces, crop_warnings(crop, faces, size)


def faces_summary(faces: FaceSamples) -> dict:
    """The face samples for the decode stage's info (and the preview's drawing)."""
    def med(a):
        return round(float(np.median(a)), 1) if len(a) else None
    return {"sampled": faces.n_sampled, "with_face": len(faces), "frames": faces.frames.tolist(),
            "centres": np.round(faces.centre, 1).tolist(), "face_height_px": med(faces.height),
            "mouth_width_px": med(faces.mouth)}


def crop_preview(video: Path, decode_info: dict, out: Path, long_side: int = 720) -> None:
    """preview/crop.png: a source frame from the middle of the video with the crop drawn on it."""
    import cv2

    from pdgs.atomic import atomic_path
    from pdgs.trainer.prepare import media
    c = decode_info["crop"]
    crop = Crop(c["x0"], c["y0"], c["side"], c.get("mode", "full"), tuple(c.get("pad", (0,) * 4)),
                c.get("face_share"))
    src = decode_info["source"]
    t = 0.5 * min(src["duration"] or 0.0, decode_info["n_frames"] / FPS)
    rgb = media.grab_frame(video, t, long_side)
    if rgb is None:
        return
    f = decode_info.get("faces")
    faces = None
    if f and f["with_face"]:
        cen = np.asarray(f["centres"], np.float64).reshape(-1, 2)
        faces = FaceSamples(np.asarray(f["frames"]), cen, np.zeros(len(cen)), np.zeros((len(cen), 4)),
                            np.zeros(len(cen)), f["sampled"])
    img = draw_crop(rgb, crop, rgb.shape[1] / src["width"], faces)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out, suffix=".png") as p:
        if not cv2.imwrite(str(p), img[:, :, ::-1]):
            raise PdgsError(f"{out}: cannot write the crop preview")


def draw_crop(rgb: np.ndarray, crop: Crop, scale: float, faces: FaceSamples | None = None) -> np.ndarray:
    """The source frame (scaled by `scale`) with the crop (green), the frame's edge where the crop
    pads past it, and the sampled face centres (red)."""
    import cv2
    img = np.ascontiguousarray(rgb).copy()
    s = scale
    x0, y0, side = crop.box
    thick = max(2, int(round(img.shape[0] / 240)))
    cv2.rectangle(img, (int(x0 * s), int(y0 * s)), (int((x0 + side) * s), int((y0 + side) * s)),
                  (0, 255, 0), thick)
    if faces is not None:
        for cx, cy in faces.centre:
            cv2.circle(img, (int(cx * s), int(cy * s)), thick + 1, (255, 0, 0), -1)
    text = f"crop {crop.mode}: x0={x0} y0={y0} side={side}"
    if crop.face_share is not None:
        text += f", face {crop.face_share:.0%} of side"
    font, weight = cv2.FONT_HERSHEY_SIMPLEX, max(1, thick // 2)
    width = cv2.getTextSize(text, font, 1.0, weight)[0][0]
    scale = min(0.25 * thick, 0.95 * (img.shape[1] - 16) / width)  # fits the picture's width
    cv2.putText(img, text, (8, 8 + int(30 * scale)), font, scale, (255, 255, 0), weight)
    return img
