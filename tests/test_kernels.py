"""RBF kernels against analytic values, and their definiteness against theory."""

import math
import warnings

import numpy as np
import pytest

from viewer.core import kernels
from viewer.core.kernels import KERNEL_NAMES
from viewer.core.kernels import KERNELS, kernel_value
from viewer.errors import PsdError

# Closed-form values computed by hand carry only float64 rounding.
RTOL_ANALYTIC = 1e-14
# float32 in, float32 out: one rounding of a few operations.
RTOL_FLOAT32 = 1e-6


@pytest.mark.parametrize(("name", "r", "sigma", "expected"), [
    ("gaussian", 0.0, 0.5, 1.0),
    ("gaussian", 2.0, 2.0, math.exp(-0.5)),
    ("gaussian", 3.0, 1.0, math.exp(-4.5)),
    ("multiquadric", 3.0, 4.0, 5.0),
    ("multiquadric", 0.0, 0.25, 0.25),
    ("inverse_multiquadric", 4.0, 3.0, 0.2),
    ("inverse_multiquadric", 0.0, 2.0, 0.5),
    ("thin_plate", math.e, 7.0, math.e**2),
    ("thin_plate", 1.0, 7.0, 0.0),
    ("thin_plate", 0.5, 7.0, 0.25 * math.log(0.5)),
    ("linear", 2.5, 9.0, 2.5),
    ("cubic", 2.0, 9.0, 8.0),
])
def test_kernel_values(name, r, sigma, expected):
    assert kernel_value(name, r, sigma) == pytest.approx(expected, rel=RTOL_ANALYTIC, abs=1e-300)
    assert KERNELS[name](np.array([r, r]), sigma) == pytest.approx([expected] * 2, rel=RTOL_ANALYTIC, abs=1e-300)


def test_thin_plate_at_zero_is_zero_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = kernels.kernel_thin_plate(np.array([0.0, 0.0, 1e-300]), 1.0)
    assert out[0] == 0.0 and out[1] == 0.0 and abs(out[2]) < 1e-290


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_float32_stays_float32(name):
    r = np.linspace(0, 3, 7, dtype=np.float32)
    out = KERNELS[name](r, np.float32(0.7))
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, KERNELS[name](r.astype(np.float64), 0.7), rtol=RTOL_FLOAT32, atol=1e-7)


def test_one_kernel_table_names_ids_and_order():
    assert tuple(KERNELS) == KERNEL_NAMES
    assert sorted(k.id for k in KERNELS.values()) == list(range(len(KERNELS)))
    assert all(k.name == name for name, k in KERNELS.items())


def test_unknown_kernel_is_a_psd_error():
    with pytest.raises(PsdError, match="unknown kernel 'gauss'.*gaussian"):
        kernel_value("gauss", 1.0, 1.0)


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_definiteness_sign(name):
    """s·Ψ is positive definite on the null space of Pᵀ for the kernel's minimum polynomial degree (theory:
    Micchelli 1986; Wendland, Scattered Data Approximation, ch. 8): the property smoothing relies on."""
    rng = np.random.default_rng(7)
    x = rng.uniform(-1, 1, (25, 3))
    r = np.linalg.norm(x[:, None] - x[None], axis=-1)
    psi = KERNELS[name].definiteness * KERNELS[name](r, 0.8)
    degree = KERNELS[name].min_polynomial
    if degree < 0:
        q = np.eye(len(x))
    else:
        p = np.ones((len(x), 1)) if degree == 0 else np.hstack([np.ones((len(x), 1)), x])
        q = np.linalg.svd(p, full_matrices=True)[0][:, p.shape[1]:]  # basis of null(Pᵀ)
    assert np.linalg.eigvalsh(q.T @ psi @ q).min() > 0
    # and the opposite sign is not (the sign matters)
    assert np.linalg.eigvalsh(-(q.T @ psi @ q)).min() < 0
