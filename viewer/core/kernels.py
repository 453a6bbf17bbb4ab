"""Radial basis kernels ψ(r): the CPU twins of ``shaders/kernels.glsl``.

Every kernel takes a distance ``r`` (pose-space units, ``u``) and a shape parameter ``sigma`` (the same units) and
is written in the simplest order, the order the GLSL twin ``kernel_<name>`` uses, so CPU and GPU round alike.
``linear``, ``cubic`` and ``thin_plate`` ignore ``sigma``. Inputs keep their float dtype (float32 in, float32 out).

Definiteness (what makes the interpolation matrix invertible, docs/interpolation.md):

- ``gaussian``, ``inverse_multiquadric``: positive definite; no polynomial needed.
- ``multiquadric``, ``linear``: conditionally *negative* definite of order 1 (so ``-ψ`` is conditionally positive
  definite, scipy's sign); well-posed with a polynomial of degree ≥ 0.
- ``thin_plate``, ``cubic``: conditionally positive definite of order 2; well-posed with a polynomial of degree ≥ 1.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from viewer.errors import PsdError


def gaussian(r, sigma):
    """``exp(-r² / (2 σ²))``.  GLSL twin: ``kernel_gaussian`` in shaders/kernels.glsl.

    Parameters
    ----------
    r : float or (...) float array, distances ≥ 0
    sigma : float > 0, the standard deviation in pose-space units

    Returns
    -------
    same shape as ``r``
    """
    r = np.asarray(r)
    return np.exp(-(r * r) / (2.0 * sigma * sigma))


def multiquadric(r, sigma):
    """``sqrt(r² + σ²)``.  GLSL twin: ``kernel_multiquadric`` in shaders/kernels.glsl."""
    r = np.asarray(r)
    return np.sqrt(r * r + sigma * sigma)


def inverse_multiquadric(r, sigma):
    """``1 / sqrt(r² + σ²)``.  GLSL twin: ``kernel_inverse_multiquadric`` in shaders/kernels.glsl."""
    r = np.asarray(r)
    return 1.0 / np.sqrt(r * r + sigma * sigma)


def thin_plate(r, sigma):
    """``r² ln r``, 0 at ``r = 0`` (its limit); ``sigma`` is ignored.

    GLSL twin: ``kernel_thin_plate`` in shaders/kernels.glsl.
    """
    r = np.asarray(r)
    safe = np.where(r > 0, r, np.ones_like(r))  # ln 1 = 0, so r = 0 gives 0 with no warning
    return r * r * np.log(safe)


def linear(r, sigma):
    """``r``; ``sigma`` is ignored.  GLSL twin: ``kernel_linear`` in shaders/kernels.glsl."""
    return np.asarray(r) * 1.0


def cubic(r, sigma):
    """``r³``; ``sigma`` is ignored.  GLSL twin: ``kernel_cubic`` in shaders/kernels.glsl."""
    r = np.asarray(r)
    return r * r * r


KERNELS: dict[str, Callable] = {
    "gaussian": gaussian,
    "multiquadric": multiquadric,
    "inverse_multiquadric": inverse_multiquadric,
    "thin_plate": thin_plate,
    "linear": linear,
    "cubic": cubic,
}

# Kernels whose value depends on sigma (the others ignore it; "auto" sigma makes no sense for them).
SHAPE_KERNELS = frozenset({"gaussian", "multiquadric", "inverse_multiquadric"})

# Lowest polynomial degree that makes the interpolation problem well-posed (-1: none needed).
MIN_POLYNOMIAL_DEGREE = {
    "gaussian": -1,
    "inverse_multiquadric": -1,
    "multiquadric": 0,
    "linear": 0,
    "thin_plate": 1,
    "cubic": 1,
}

# Sign s with which s·ψ is (conditionally) positive definite: smoothing adds s·λ to the diagonal, so that it
# regularises for every kernel (scipy flips the kernel instead: its linear is -r, its multiquadric -sqrt(1+r²)).
DEFINITENESS_SIGN = {
    "gaussian": 1.0,
    "inverse_multiquadric": 1.0,
    "multiquadric": -1.0,
    "linear": -1.0,
    "thin_plate": 1.0,
    "cubic": 1.0,
}


def check_kernel_name(name: str) -> str:
    """Return ``name`` if it is a known kernel, else raise :class:`PsdError` listing the valid names."""
    if name not in KERNELS:
        raise PsdError(f"unknown kernel {name!r}, expected one of {', '.join(sorted(KERNELS))}")
    return name


def kernel_value(name: str, r, sigma):
    """ψ_name(r; σ), dispatched by name (the shader switches on ``viewer.core.frame.KERNEL_IDS`` instead).

    Parameters
    ----------
    name : str, a key of :data:`KERNELS`
    r : float or (...) float array
    sigma : float

    Returns
    -------
    same shape as ``r``
    """
    return KERNELS[check_kernel_name(name)](r, sigma)
