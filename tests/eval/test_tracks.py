"""eval.tracks.with_tracked_part: the model's deformation with one half of the face tracked, by the
bundle's rest mask (known answers on a three-vertex face)."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.eval.tracks import with_tracked_part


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
