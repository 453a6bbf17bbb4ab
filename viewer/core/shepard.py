"""Shepard (inverse-distance) interpolation activations.

``a_k(x) = r_k^-p / Σ_j r_j^-p`` with ``r_k = ‖x − x_k‖``; the displacement is ``Σ_k a_k D_k`` (the coefficients
are the example displacements themselves, no solve). Properties (docs/interpolation.md): the weights are ≥ 0 and
sum to 1; at an example the weights are one-hot (exact reproduction); far from every example they tend to 1/N
(the mean of the examples); the interpolant is flat (zero gradient) at each example when p > 1.
"""

from __future__ import annotations

import numpy as np

from viewer.errors import PsdError


def check_examples(centers, names) -> None:
    """The examples Shepard interpolates: at least one, all finite (a PsdError naming the example otherwise)."""
    centers = np.asarray(centers, dtype=np.float64)
    if centers.ndim != 2 or len(centers) == 0:
        raise PsdError("the pose space has no examples, expected at least 1", field=("examples",))
    bad = np.flatnonzero(~np.isfinite(centers).all(axis=1))
    if bad.size:
        raise PsdError(f"example {names[bad[0]]!r} (index {bad[0]}) has a non-finite pose {centers[bad[0]].tolist()}",
                       field=("examples",))


def shepard_activations(centers, x, *, power: float = 2.0) -> np.ndarray:
    """Normalised inverse-distance weights of the examples at pose(s) ``x``.

    Computed as ``(r_min / r_k)^p`` normalised (distances pre-scaled per query), which neither divides by zero
    at an example nor overflows or underflows far away. Where ``x`` coincides with examples (r = 0) the weight is shared equally among those (one-hot for one).

    Parameters
    ----------
    centers : (N, D) float, example poses
    x : (D,) or (Q, D) float
    power : float > 0, the exponent p

    Returns
    -------
    (N,) or (Q, N) float64, rows sum to 1
    """
    if not (np.isfinite(power) and power > 0):
        raise PsdError(f"Shepard power {power!r}, expected a finite number > 0")
    centers = np.asarray(centers, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    single = x.ndim == 1
    q = x.reshape(1, -1) if single else x
    if q.ndim != 2 or q.shape[1] != centers.shape[1] or len(centers) == 0:
        raise PsdError(f"pose has shape {x.shape} for {len(centers)} examples of shape {centers.shape[1:]}, "
                       "expected (D,) or (Q, D) matching the examples and at least one example")
    diff = q[:, None, :] - centers[None, :, :]
    if diff.shape[2] == 0:  # a pose space without axes: every example is at the one pose there is
        return np.full((len(q), len(centers)), 1.0 / len(centers))[0 if single else slice(None)]
    scale = np.abs(diff).max(axis=(1, 2), keepdims=True)  # per query: r / scale cannot overflow when squared
    diff = np.divide(diff, scale, out=np.zeros_like(diff), where=scale > 0)
    r = np.sqrt(np.einsum("qnd,qnd->qn", diff, diff))  # distances / scale: only their ratios matter
    r_min = r.min(axis=1, keepdims=True)
    at_example = r_min[:, 0] == 0
    ratio = np.divide(r_min, r, out=np.zeros_like(r), where=r > 0)
    w = ratio**power
    w[at_example] = (r[at_example] == 0).astype(np.float64)
    w /= w.sum(axis=1, keepdims=True)
    return w[0] if single else w
