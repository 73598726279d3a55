"""eval.tracks.with_tracked_part: the model's deformation with one half of the face tracked, by the
bundle's rest mask (known answers on a three-vertex face); eval.tracks.model_on_clip: a window of the
clip gets the clip's context (a convolutional stand-in model against its run on the whole clip)."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.eval.tracks import model_on_clip, with_tracked_part
from pdgs.timebase import SAMPLES_PER_FRAME


def test_each_half_is_taken_by_the_rest_mask():
    model = np.zeros((2, 3, 3), np.float32)
    tracked = np.ones((2, 3, 3), np.float32)
    lower = np.array([1.0, 0.25, 0.0], np.float32)  # a lip vertex, one between, a brow vertex
    upper_tracked = with_tracked_part(model, tracked, lower, "upper")
    lower_tracked = with_tracked_part(model, tracked, lower, "lower")
    np.testing.assert_allclose(upper_tracked[:, :, 0], [[0.0, 0.75, 1.0]] * 2)
    np.testing.assert_allclose(lower_tracked[:, :, 0], [[1.0, 0.25, 0.0]] * 2)
    # The two halves sum to the whole: model + tracked on every vertex.
    np.testing.assert_allclose(upper_tracked + lower_tracked, model + tracked)
    assert upper_tracked.dtype == np.float32


def test_a_part_that_is_not_a_half_is_refused():
    with pytest.raises(ValueError, match="upper"):
        with_tracked_part(np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), np.ones(1), "eyes")


class _WindowModel:
    """A convolutional stand-in for player.motion.MotionModel: deform_t = the sum of the features of
    frames t - 2 .. t + 3 inside the input (what runs past the input's ends counts nothing), with
    MotionModel's context sizes (its half-widths plus one); records the audio it was given."""

    history, lookahead = 3, 4

    def __init__(self):
        self.audio = []

    def run(self, features, tokens, blink, audio=None):
        assert len(features) == len(tokens) == len(blink)
        self.audio.append(audio)
        padded = np.pad(np.asarray(features, np.float32), ((2, 3),))
        deform = np.stack([padded[t:t + 6].sum() for t in range(len(features))])
        return np.broadcast_to(deform[:, None, None], (len(features), 1, 3)).copy(), blink.astype(np.float32)


class _Clip:
    n_frames = 20
    features = np.arange(1, 21, dtype=np.float32)
    phone_tokens = np.zeros(20, np.int64)
    blink = np.linspace(0.0, 1.0, 20, dtype=np.float32)

    def audio(self):
        return np.arange(20 * SAMPLES_PER_FRAME, dtype=np.float32)


def test_model_on_clip_gives_a_window_the_context_of_the_whole_clip():
    model, clip = _WindowModel(), _Clip()
    whole, whole_gate = model.run(clip.features, clip.phone_tokens, clip.blink)
    for first, end in ((8, 14), (0, 5), (15, 20), (0, 20)):
        deform, gate = model_on_clip(model, clip, first, end)
        np.testing.assert_array_equal(deform, whole[first:end])
        np.testing.assert_array_equal(gate, whole_gate[first:end])
        lo, hi = max(0, first - model.history), min(20, end + model.lookahead)  # the audio of the run's frames
        np.testing.assert_array_equal(model.audio[-1], clip.audio()[lo * SAMPLES_PER_FRAME:hi * SAMPLES_PER_FRAME])
    cut, _ = model.run(clip.features[8:14], clip.phone_tokens[8:14], clip.blink[8:14])  # the window alone
    assert not np.array_equal(cut, whole[8:14])  # would differ at its edges
