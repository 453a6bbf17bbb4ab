"""viewer.commands.imagediff: the two-knob image tolerance on images whose differences are known by construction."""

import numpy as np

from viewer.commands.imagediff import compare_images, diff_image


def test_identical_images_match_with_zero_difference():
    image = np.random.default_rng(0).integers(0, 256, (20, 30, 4), dtype=np.uint8)
    result = compare_images(image, image.copy())
    assert result.matches and result.worst == 0 and result.fraction == 0.0


def test_the_threshold_and_the_budget():
    expected = np.zeros((10, 10, 4), np.uint8)
    actual = expected.copy()
    actual[0, 0, 1] = 5  # at the threshold: not a difference
    assert compare_images(actual, expected, threshold=5).fraction == 0.0
    actual[0, 0, 1] = 6  # one pixel of 100 over it
    result = compare_images(actual, expected, threshold=5, max_fraction=0.01)
    assert result.fraction == 0.01 and result.worst == 6 and result.matches
    assert not compare_images(actual, expected, threshold=5, max_fraction=0.009).matches


def test_a_size_mismatch_never_matches_and_rgb_equals_opaque_rgba():
    a = np.zeros((4, 4, 3), np.uint8)
    assert compare_images(a, np.zeros((4, 5, 3), np.uint8)).matches is False
    rgba = np.concatenate([a, np.full((4, 4, 1), 255, np.uint8)], axis=2)
    assert compare_images(a, rgba).matches


def test_diff_image_amplifies_and_is_opaque():
    a = np.zeros((2, 2, 4), np.uint8)
    b = a.copy()
    b[1, 1, 0] = 3
    d = diff_image(a, b, amplification=10)
    assert d[1, 1, 0] == 30 and d[0, 0, 0] == 0 and (d[..., 3] == 255).all()
