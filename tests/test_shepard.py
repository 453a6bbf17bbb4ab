"""Shepard inverse-distance activations: analytic values and the interpolation properties."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from viewer.core.shepard import shepard_activations
from viewer.errors import PsdError

# Sums of a few float64 terms.
ATOL_SUM = 1e-12
# Far away the weights differ from 1/N by O(spread / distance): 1e-4 at distance 1e5 from examples in [-1, 1].
ATOL_FAR = 1e-4


def test_analytic_two_points():
    # 1-D, centres 0 and 1, x = 0.25, p = 2: weights ∝ 1/0.0625 and 1/0.5625, i.e. 9 : 1
    w = shepard_activations(np.array([[0.0], [1.0]]), np.array([0.25]))
    np.testing.assert_allclose(w, [0.9, 0.1], rtol=1e-14)
    # p = 1: 1/0.25 : 1/0.75 = 3 : 1
    np.testing.assert_allclose(shepard_activations(np.array([[0.0], [1.0]]), np.array([0.25]), power=1.0),
                               [0.75, 0.25], rtol=1e-14)


def test_exact_at_the_data_without_warnings():
    rng = np.random.default_rng(3)
    centers = rng.uniform(-1, 1, (9, 4))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        batch = shepard_activations(centers, centers)
    np.testing.assert_array_equal(batch, np.eye(9))
    values = rng.normal(size=(9, 5))
    np.testing.assert_allclose(batch @ values, values, rtol=0, atol=0)


def test_coincident_examples_share_the_weight():
    centers = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(shepard_activations(centers, np.array([1.0, 0.0])), [0.0, 0.5, 0.5])


def test_far_away_is_the_mean():
    rng = np.random.default_rng(4)
    centers = rng.uniform(-1, 1, (7, 3))
    w = shepard_activations(centers, np.array([1e5, -2e5, 3e4]))
    np.testing.assert_allclose(w, np.full(7, 1 / 7), atol=ATOL_FAR)
    # very far: no underflow to 0/0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w = shepard_activations(centers, np.array([1e200, 0.0, 0.0]))
    np.testing.assert_allclose(w, np.full(7, 1 / 7), atol=ATOL_SUM)


def test_batch_matches_single():
    rng = np.random.default_rng(5)
    centers = rng.uniform(-1, 1, (6, 2))
    x = rng.uniform(-2, 2, (10, 2))
    batch = shepard_activations(centers, x, power=3.0)
    assert batch.shape == (10, 6)
    for i in range(10):
        np.testing.assert_allclose(batch[i], shepard_activations(centers, x[i], power=3.0), rtol=1e-15)


def test_bad_arguments():
    with pytest.raises(PsdError, match="power"):
        shepard_activations(np.zeros((2, 2)), np.zeros(2), power=0.0)
    with pytest.raises(PsdError, match="expected"):
        shepard_activations(np.zeros((2, 2)), np.zeros(3))


@settings(max_examples=60, deadline=None)
@given(centers=arrays(np.float64, (5, 3), elements=st.floats(-10, 10)),
       x=arrays(np.float64, (3,), elements=st.floats(-10, 10)),
       power=st.floats(0.5, 6))
def test_weights_are_a_partition_of_unity(centers, x, power):
    w = shepard_activations(centers, x, power=power)
    assert np.all(w >= 0)
    assert abs(w.sum() - 1) < ATOL_SUM
    # Distances scaled first: tiny offsets (1e-286) would underflow to 0 when squared and tie with exact hits.
    diff = centers - x
    scale = np.abs(diff).max() or 1.0
    nearest = np.argmin(np.linalg.norm(diff / scale, axis=1))
    assert w[nearest] == pytest.approx(w.max())
