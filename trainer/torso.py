"""The torso's own motion (issue 11): how far the shoulders and clothes below the chin moved in each
frame since the seeding frame, measured on the dataset's frames, as the camera-space translation that
the static Gaussians follow (each by 1 - its follow weight; docs/training.md "Posing").

The head pose does not carry it: on the shared Obama clip the collar moves by up to 17 px (of 256)
against the seeding frame while the head turns and sways, and static Gaussians averaged over all
those positions blur the collar and let the shirt show at the neck.

Measure, per frame t (numpy and OpenCV, no torch):
  band     the rows from the clip's median chin row (mediapipe point 152) to the bottom; fewer than
           MIN_BAND x S rows: no torso to measure, all zeros
  image    the grey frame times its person mask, over the band (the plate is still, the person's
           silhouette moves with the body; cutting the face hull out measured worse: its moving
           edge wins the correlation)
  shift    the phase correlation surface (numpy FFT, Hann window) of frame t against the seeding
           frame, and its peak **near the neighbouring frame's shift** (within MAX_STEP x S px),
           tracked outward from the seeding frame (shift 0) both ways: of the CANDIDATES highest
           local maxima there, the one whose shift brings the band closest to the seeding frame's
           (mean absolute difference over the pixels both cover). The highest alone is not enough:
           on the Obama clip a striped tie puts a second peak 9 px from the true shift that won in
           frames 4-20 (-8 px where the body was 17 px up: the avatar's collar then trained 9 px
           off and a skin-coloured patch covered it in the first second pdgs-play shows); sub-pixel by a parabola
           through the peak and its neighbours: (du, dv) px, frame t's content moved right and
           down by that. The global peak is not trusted: on the shared Andrew clip it jumps
           between +17 and -17 px for 55 frames (his hands in the band), which the body cannot do
           in 1/30 s. Frames whose local peak is weaker than MIN_RESPONSE keep the neighbour's
           shift (and are not a step for the next frame)
  smooth   a running median over 2 x SMOOTH + 1 frames (tracking noise, not the body's motion)
  check    every band moved back by its shift against the seeding frame's band: the mean absolute
           difference with the shifts and without (the fixed torso). Unless the shifts lower it by
           MIN_GAIN, the band's motion is not a translation the static Gaussians could follow, and
           the track is all zeros: on the shared Andrew clip (a plain shirt below a thin band; the
           neck, turning with the head, and the shoulders' outline are what correlates) the shifts
           raise it from 0.047 to 0.064; on the Obama clip they lower it from 0.070 to 0.051
  metres   (du z / fx, dv z / fy, 0) at the seeding frame's head depth z (where the static Gaussians
           were seeded), camera coordinates
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

CHIN = 152  # mediapipe face mesh: the chin's lowest point
MIN_BAND = 0.08  # of the frame size: a thinner band has no torso to measure
MIN_RESPONSE = 0.05  # phase correlation peaks weaker than this are not trusted
MAX_STEP = 0.02  # of the frame size: the most the torso moves between two frames (5 px at 256)
CANDIDATES = 4  # local correlation maxima near the neighbour's shift that are compared on the images
SMOOTH = 2  # running median half width, frames
MIN_GAIN = 0.1  # the shifts must explain this share of the band's difference to the seeding frame
THRESHOLD = 128  # mask pixels >= this are in


def band_start(chin_rows: np.ndarray, size: int) -> int | None:
    """The first row of the torso band from the chin rows [T] (pixels); None when too thin."""
    y0 = min(size, max(0, int(np.floor(np.median(np.asarray(chin_rows, np.float64))))))
    return y0 if size - y0 >= MIN_BAND * size else None


def torso_image(frame: np.ndarray, person: np.ndarray, y0: int) -> np.ndarray:
    """frame [S, S, 3] uint8, person mask [S, S] uint8 -> [S - y0, S] float32: the grey person
    below row y0 (the plate black)."""
    grey = frame.astype(np.float32).mean(-1) / 255.0
    return (grey * (person >= THRESHOLD))[y0:]


def _spectrum(img: np.ndarray, window: np.ndarray) -> np.ndarray:
    return np.fft.rfft2((img - img.mean()) * window)


def correlation(reference_spectrum: np.ndarray, img: np.ndarray, window: np.ndarray) -> np.ndarray:
    """The phase correlation surface [H, W] of img [H, W] against the reference whose
    _spectrum(reference, window) is given: its value at (dv, du) (indices modulo H, W) is high where
    img is the reference moved by (du, dv)."""
    cross = _spectrum(img, window) * np.conj(reference_spectrum)
    cross /= np.maximum(np.abs(cross), 1e-12)
    return np.fft.irfft2(cross, s=img.shape)


def _parabola(lo: float, mid: float, hi: float) -> float:
    """The offset in (-0.5, 0.5) of a parabola's peak through three samples at -1, 0, 1."""
    den = lo - 2.0 * mid + hi
    return 0.0 if den >= 0 else float(np.clip(0.5 * (lo - hi) / den, -0.5, 0.5))


def local_peaks(surface: np.ndarray, near: tuple[float, float], radius: float,
                count: int = 1) -> list[tuple[float, float, float]]:
    """The `count` highest local maxima of the correlation surface [H, W] within `radius` px of the
    shift `near` (du, dv), highest first -> [(du, dv, value)]; sub-pixel by a parabola along each
    axis. Always at least one: the window's highest point."""
    h, w = surface.shape
    r = int(np.ceil(radius))
    cu, cv = int(round(near[0])), int(round(near[1]))
    du = np.arange(cu - r - 1, cu + r + 2)  # one more on each side: the maxima test sees their neighbours
    dv = np.arange(cv - r - 1, cv + r + 2)
    values = surface[np.ix_(dv % h, du % w)]
    inside = (du[None, :] - near[0]) ** 2 + (dv[:, None] - near[1]) ** 2 <= radius ** 2
    inner = values[1:-1, 1:-1]
    is_max = np.ones_like(inner, bool)
    for sv in (-1, 0, 1):
        for su in (-1, 0, 1):
            if sv or su:
                is_max &= inner >= values[1 + sv:values.shape[0] - 1 + sv, 1 + su:values.shape[1] - 1 + su]
    keep = inside[1:-1, 1:-1]
    best = np.where(keep, inner, -np.inf)
    top = np.unravel_index(int(np.argmax(best)), best.shape)  # the window's highest point (maybe on its rim)
    picks = [top] + [ij for ij in zip(*np.nonzero(keep & is_max), strict=True) if ij != top]
    picks = sorted(picks, key=lambda ij: -inner[ij])[:max(1, count)]
    out = []
    for iv, iu in picks:
        u, v = int(du[iu + 1]), int(dv[iv + 1])
        peak = float(surface[v % h, u % w])
        fu = _parabola(surface[v % h, (u - 1) % w], peak, surface[v % h, (u + 1) % w])
        fv = _parabola(surface[(v - 1) % h, u % w], peak, surface[(v + 1) % h, u % w])
        out.append((u + fu, v + fv, peak))
    return out


def local_peak(surface: np.ndarray, near: tuple[float, float], radius: float) -> tuple[float, float, float]:
    """The highest point of the correlation surface [H, W] within `radius` px of the shift `near`
    (du, dv) -> (du, dv, its value); sub-pixel by a parabola along each axis."""
    return local_peaks(surface, near, radius)[0]


def _moved_back(img: np.ndarray, shift) -> np.ndarray:
    """img [H, W] moved back by shift (du, dv) px (bilinear; uncovered pixels 0)."""
    h, w = img.shape
    m = np.float32([[1, 0, -shift[0]], [0, 1, -shift[1]]])
    return cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_LINEAR)


def overlap_error(img: np.ndarray, reference: np.ndarray, shift) -> float:
    """The mean absolute difference of img [H, W] moved back by shift (du, dv) px to the reference,
    over the pixels both cover (a larger shift uncovers more rows of a thin band; they do not count)."""
    valid = _moved_back(np.ones_like(img), shift) > 0.999
    return float(np.abs(_moved_back(img, shift) - reference)[valid].mean()) if valid.any() else float("inf")


def image_shifts(images, reference_index: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Band images (a sequence of [H, W] float32) against images[reference_index] -> (shifts [T, 2]
    px (du, dv): the image's content moved right / down by that, peak responses [T]), each frame's
    peak searched within `radius` px of its neighbour's toward the reference (tracked outward from
    the reference, where the shift is 0): of the CANDIDATES highest local maxima there, the one
    whose shift moves the image back closest to the reference (overlap_error); a weak peak
    (< MIN_RESPONSE) keeps the neighbour's shift."""
    n = len(images)
    reference = images[reference_index]
    window = cv2.createHanningWindow((reference.shape[1], reference.shape[0]), cv2.CV_64F)
    spectrum = _spectrum(reference, window)  # once: every frame is correlated against it
    shifts = np.zeros((n, 2), np.float64)
    responses = np.ones(n, np.float64)
    for order in (range(reference_index, n), range(reference_index - 1, -1, -1)):
        near = (0.0, 0.0)  # the reference's own shift
        for t in order:
            peaks = local_peaks(correlation(spectrum, images[t], window), near, radius, CANDIDATES)
            du, dv, peak = min(peaks, key=lambda p: overlap_error(images[t], reference, p[:2]))
            responses[t] = peak
            if peak >= MIN_RESPONSE:
                near = (du, dv)
            shifts[t] = near
    return shifts, responses


def smooth_shifts(shifts: np.ndarray, smooth: int = SMOOTH) -> np.ndarray:
    """[T, 2] shifts -> a running median of 2 smooth + 1 frames (edges: the window shrinks)."""
    shifts = np.asarray(shifts, np.float64)
    out = np.empty_like(shifts)
    for i in range(len(shifts)):
        out[i] = np.median(shifts[max(0, i - smooth):i + smooth + 1], axis=0)
    return out


def shifted_back_error(bands, reference_index: int, shifts: np.ndarray) -> float:
    """The mean absolute difference of every band [H, W] moved back by its shift (shifts [T, 2] px)
    to the reference band (uncovered pixels count as 0)."""
    reference = bands[reference_index]
    errors = [np.abs(_moved_back(img, shift) - reference).mean()
              for img, shift in zip(bands, np.asarray(shifts, np.float64), strict=True)]
    return float(np.mean(errors))


@dataclass
class TorsoFit:
    track: np.ndarray  # [T, 3] float32 camera-space metres since the seeding frame (zeros: not used)
    fixed_error: float  # the bands' difference to the seeding frame's, the torso fixed
    moved_error: float  # the same, each band moved back by its shift
    used: bool  # the shifts lowered it by MIN_GAIN

    def describe(self) -> str:
        verdict = "follows the frames" if self.used else "stays fixed (its motion is not a translation)"
        return (f"the torso {verdict}: the band's difference to the seeding frame {self.fixed_error:.3f} "
                f"fixed, {self.moved_error:.3f} moved back by its shifts")


def torso_fit(ds, reference_frame: int) -> TorsoFit:
    """The dataset's torso motion since `reference_frame`, with its check (the module docstring)."""
    size = int(ds.size)
    n = int(ds.n_frames)
    y0 = band_start(np.asarray(ds.landmarks)[:, CHIN, 1], size)
    if y0 is None:
        return TorsoFit(np.zeros((n, 3), np.float32), 0.0, 0.0, False)
    bands = [torso_image(ds.frame(t), ds.mask("person", t), y0) for t in range(n)]
    shifts, _ = image_shifts(bands, reference_frame, MAX_STEP * size)
    px = smooth_shifts(shifts)
    px = px - px[reference_frame]  # the seeding frame is where the static Gaussians are
    fixed = shifted_back_error(bands, reference_frame, np.zeros_like(px))
    moved = shifted_back_error(bands, reference_frame, px)
    used = moved <= (1.0 - MIN_GAIN) * fixed
    if not used:
        return TorsoFit(np.zeros((n, 3), np.float32), fixed, moved, False)
    cam = ds.camera(reference_frame)
    z = float(np.asarray(ds.head_pose)[reference_frame][2, 3])
    track = np.stack([px[:, 0] * z / cam.fx, px[:, 1] * z / cam.fy, np.zeros(n)], 1).astype(np.float32)
    return TorsoFit(track, fixed, moved, True)


def torso_track(ds, reference_frame: int) -> np.ndarray:
    """The dataset's torso motion since `reference_frame` -> [T, 3] float32 camera-space metres
    (zeros when the frames show no torso below the chin, or its motion is not a translation)."""
    return torso_fit(ds, reference_frame).track
