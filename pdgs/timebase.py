"""The one timebase every wing shares: speech at 16 kHz mono, video at 25 frames/s, so one video
frame is 40 ms = 640 audio samples. Features, phoneme tokens, datasets, bundles and the player's
frames all count in these units (docs/dataset-format.md, docs/bundle-format.md)."""

SAMPLE_RATE = 16000                      # Hz, mono
FPS = 25                                 # video frames per second
SAMPLES_PER_FRAME = SAMPLE_RATE // FPS   # 640
FRAME_SECONDS = 1.0 / FPS                # 0.04 s

assert SAMPLES_PER_FRAME * FPS == SAMPLE_RATE  # a frame is a whole number of samples


def frame_times(n_frames: int, centre: bool = False):
    """Start (or centre) time in seconds of frames 0..n-1: t / FPS (or (t + 0.5) / FPS), [n] float64."""
    import numpy as np

    return (np.arange(n_frames) + (0.5 if centre else 0.0)) / FPS
