"""Audio features shared by the trainer and the player (torch-free): loading and log-mel rows."""

from pdgs.features.audio import load_audio, write_wav16
from pdgs.features.mel import FEATURE_VERSION, compute_features, feature_info, n_frames_for

__all__ = ["FEATURE_VERSION", "compute_features", "feature_info", "load_audio", "n_frames_for", "write_wav16"]
