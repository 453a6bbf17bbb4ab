"""Radial basis kernels ψ(r): the one kernel table, and the CPU twins of ``shaders/kernels.glsl``.

Every kernel takes a distance ``r`` (pose-space units, ``u``) and a shape parameter ``sigma`` (the same units) and
is written in the simplest order, the order its GLSL twin of the same name uses, so CPU and GPU round alike.
``kernel_linear``, ``kernel_cubic`` and ``kernel_thin_plate`` ignore ``sigma``. Inputs keep their float dtype
(float32 in, float32 out).

:data:`KERNELS` is the only table of kernels: name, shader id, function, whether σ shapes it, the lowest polynomial
degree that makes the interpolation well-posed, and the sign of its definiteness. Everything else (the rig-format
parser, the command line, the viewer, the shader plan) reads it.

Definiteness (what makes the interpolation matrix invertible, docs/interpolation.md):

- ``gaussian``, ``inverse_multiquadric``: positive definite; no polynomial needed.
- ``multiquadric``, ``linear``: conditionally *negative* definite of order 1 (so ``-ψ`` is conditionally positive
  definite, scipy's sign); well-posed with a polynomial of degree ≥ 0.
- ``thin_plate``, ``cubic``: conditionally positive definite of order 2; well-posed with a polynomial of degree ≥ 1.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from viewer.errors import PsdError


def kernel_gaussian(r, sigma):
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


def kernel_linear(r, sigma):
    """``r``; ``sigma`` is ignored.  GLSL twin: ``kernel_linear`` in shaders/kernels.glsl."""
    return np.asarray(r) * 1.0


def kernel_cubic(r, sigma):
    """``r³``; ``sigma`` is ignored.  GLSL twin: ``kernel_cubic`` in shaders/kernels.glsl."""
    r = np.asarray(r)
    return r * r * r


def kernel_thin_plate(r, sigma):
    """``r² ln r``, 0 at ``r = 0`` (its limit); ``sigma`` is ignored.

    GLSL twin: ``kernel_thin_plate`` in shaders/kernels.glsl.
    """
    r = np.asarray(r)
    safe = np.where(r > 0, r, np.ones_like(r))  # ln 1 = 0, so r = 0 gives 0 with no warning
    return r * r * np.log(safe)


def kernel_multiquadric(r, sigma):
    """``sqrt(r² + σ²)``.  GLSL twin: ``kernel_multiquadric`` in shaders/kernels.glsl."""
    r = np.asarray(r)
    return np.sqrt(r * r + sigma * sigma)


def kernel_inverse_multiquadric(r, sigma):
    """``1 / sqrt(r² + σ²)``.  GLSL twin: ``kernel_inverse_multiquadric`` in shaders/kernels.glsl."""
    r = np.asarray(r)
    return 1.0 / np.sqrt(r * r + sigma * sigma)


@dataclasses.dataclass(frozen=True)
class Kernel:
    """One row of the kernel table.

    Attributes
    ----------
    name : str
        The name in files, on the command line and in the UI.
    id : int
        The shader's id (``kernel_value`` in shaders/kernels.glsl switches on it).
    function : callable ``(r, sigma) -> ψ``
    shaped : bool
        True when σ changes the kernel (gaussian, multiquadrics); the others have no width to tune.
    min_polynomial : int
        Lowest polynomial degree that makes the problem well-posed (−1: none needed).
    definiteness : float
        Sign ``s`` with which ``s·ψ`` is (conditionally) positive definite: smoothing adds ``s·λ`` to the diagonal so
        that it regularises for every kernel (scipy flips the kernel instead: its linear is −r).
    positive_definite : bool
        Strictly positive definite without a polynomial: the system is SPD and Cholesky applies.
    """

    name: str
    id: int
    function: Callable
    shaped: bool
    min_polynomial: int
    definiteness: float
    positive_definite: bool

    def __call__(self, r, sigma):
        return self.function(r, sigma)


KERNELS: dict[str, Kernel] = {k.name: k for k in (
    Kernel("gaussian", 0, kernel_gaussian, True, -1, 1.0, True),
    Kernel("linear", 1, kernel_linear, False, 0, -1.0, False),
    Kernel("cubic", 2, kernel_cubic, False, 1, 1.0, False),
    Kernel("thin_plate", 3, kernel_thin_plate, False, 1, 1.0, False),
    Kernel("multiquadric", 4, kernel_multiquadric, True, 0, -1.0, False),
    Kernel("inverse_multiquadric", 5, kernel_inverse_multiquadric, True, -1, 1.0, True),
)}

#: Kernel names in table order (the order menus and ``--kernel`` list them).
KERNEL_NAMES: tuple[str, ...] = tuple(KERNELS)


def lookup(name: str) -> Kernel:
    """The table row of ``name``, else :class:`PsdError` listing the valid names (field ``solver.kernel``)."""
    try:
        return KERNELS[name]
    except (KeyError, TypeError):
        raise PsdError(f"unknown kernel {name!r}, expected one of {', '.join(KERNEL_NAMES)}",
                       field=("solver", "kernel")) from None


def kernel_value(kernel: str, r, sigma):
    """ψ_name(r; σ), dispatched by name.  GLSL twin: ``kernel_value`` (which switches on :attr:`Kernel.id`).

    Parameters
    ----------
    kernel : str, a key of :data:`KERNELS` (the shader takes its id)
    r : float or (...) float array
    sigma : float

    Returns
    -------
    same shape as ``r``
    """
    return lookup(kernel)(r, sigma)
