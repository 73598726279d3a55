"""Settings of `pdgs-prepare`, one frozen dataclass; each field's comment is its CLI help."""

from __future__ import annotations

from dataclasses import dataclass

from pdgs import timebase


@dataclass(frozen=True)
class PrepareConfig:
    size: int = 256  # output frame side in pixels (square); the quick preset trains at 256
    max_seconds: float | None = None  # use only the first N seconds of the video
    crop: str = "auto"  # auto (face-framed, head and shoulders), full (largest square) or X,Y,SIZE
    fov_deg: float = 20.0  # horizontal = vertical field of view of the fixed pinhole camera
    max_gap: int = 12  # longest run of frames without a face that is interpolated (else an error)
    landmark_sigma: float = 0.7  # temporal Gaussian smoothing of landmarks, in frames
    pose_sigma: float = 1.5  # temporal Gaussian smoothing of head pose and face depth, in frames
    n_basis: int = 24  # expression blendshapes (PCA components of the residuals)
    jpeg_quality: int = 95
    background_samples: int = 64  # frames sampled for the background plate (bounds its memory)
    test_fraction: float = 1.0 / 11.0  # the last share of frames held out for testing
    asr: str | None = None  # words without a transcript: whisper, pocketsphinx (default: whisper when installed)
    asr_model: str | None = None  # a faster-whisper model folder instead of the packaged tiny.en

    FPS = timebase.FPS  # the shared timebase (pdgs.timebase), not settings
    SAMPLE_RATE = timebase.SAMPLE_RATE

    def __post_init__(self):
        from pdgs.errors import PdgsError
        if not 64 <= self.size <= 4096:
            raise PdgsError(f"--size must be in [64, 4096], got {self.size}")
        if self.max_seconds is not None and self.max_seconds <= 0:
            raise PdgsError("--max-seconds must be positive")
        # settings are hashed: 4 and 4.0 must give the same key
        for name in ("max_seconds", "fov_deg", "landmark_sigma", "pose_sigma", "test_fraction"):
            v = getattr(self, name)
            object.__setattr__(self, name, None if v is None else float(v))
        if not 1.0 <= self.fov_deg <= 120.0:
            raise PdgsError("--fov must be in [1, 120] degrees")
        from pdgs.trainer.prepare.framing import parse_crop
        spec = parse_crop(self.crop)  # raises on a bad value; stored normalised (it is hashed)
        object.__setattr__(self, "crop", spec if isinstance(spec, str) else ",".join(map(str, spec)))
        if self.max_gap < 0:
            raise PdgsError("--max-gap must be >= 0")
        from pdgs.phonemes.asr import BACKENDS
        if self.asr not in (None, *BACKENDS):
            raise PdgsError(f"--asr must be one of {', '.join(BACKENDS)}, got {self.asr!r}")
