"""``psd tune``: leave-one-out error of each kernel over the widths and smoothings a rig could use.

For each kernel: the σ grid ``sigma="auto"`` searches (``rbf.AUTO_SIGMA_GRID`` log-spaced points over
``rbf.AUTO_SIGMA_RANGE`` × the median nearest-neighbour distance of the examples; one point for kernels without
σ) × :data:`SMOOTHINGS`; at each, Rippa's closed-form leave-one-out error over every vertex coordinate (through the
Gram matrix of the example deltas: O(N³) whatever the mesh), the condition number, and whether the solve would be
refused. The best setting is the smallest error among the ones the solve accepts; per example, the error of
predicting it from the others at that setting says which example the rest predict worst.

The baseline is predicting zero (no interpolation at all): its leave-one-out error is the RMS of the deltas
themselves. A best setting that does not beat it by :data:`INFORMATIVE_GAIN` means the examples do not predict one
another (independent shapes, as a face's expressions often are): leave-one-out cannot choose a setting then, and
``psd tune --write`` keeps the file's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from viewer.core import rbf
from viewer.core.kernels import KERNEL_NAMES, KERNELS
from viewer.core.posespace import SolverSettings
from viewer.errors import PsdError

SMOOTHINGS = (0.0, 1e-6, 1e-4, 1e-2)
#: The best setting must predict left-out examples this much better than zero to be worth choosing.
INFORMATIVE_GAIN = 0.95


@dataclasses.dataclass
class TuneRow:
    kernel: str
    sigma: float | None  # None for kernels without a width
    smoothing: float
    polynomial: int
    loo_rms: float  # inf where undefined or refused
    condition: float
    refused: str | None  # why the solve would refuse this setting, None when accepted


@dataclasses.dataclass
class TuneResult:
    rows: list[TuneRow]
    best: TuneRow | None
    per_example: list[tuple[str, float]]  # (example, LOO RMS when left out) at the best setting, worst first
    zero_rms: float = np.inf  # the LOO RMS of predicting zero (the deltas' own RMS): the baseline

    @property
    def informative(self) -> bool:
        """True when the best setting predicts left-out examples clearly better than zero."""
        return self.best is not None and self.best.loo_rms < INFORMATIVE_GAIN * self.zero_rms

    def settings(self, base: SolverSettings) -> SolverSettings:
        b = self.best
        return base.replace(method="rbf", kernel=b.kernel, sigma=b.sigma if b.sigma is not None else base.sigma,
                            smoothing=b.smoothing, polynomial=b.polynomial)


def per_example_loo(a: np.ndarray, n: int, gram: np.ndarray, m: int) -> np.ndarray:
    """Mean squared leave-one-out error of each example (Rippa: ``‖c_k‖² / (A⁻¹)_kk² / m``), ``(N,)``."""
    inv = np.linalg.inv(a)
    rows = inv[:n, :n]
    denom = np.diag(inv)[:n]
    norms = np.einsum("ki,ij,kj->k", rows, gram, rows)
    with np.errstate(divide="ignore", invalid="ignore"):
        return norms / denom**2 / m


def tune(centers: np.ndarray, names: list[str], gram: np.ndarray, m: int, *, kernels=None, polynomial=None,
         box=None) -> TuneResult:
    """The table of :func:`TuneRow` over ``kernels`` (default all six) at each kernel's minimum polynomial degree
    (or ``polynomial``)."""
    kernels = list(kernels or KERNEL_NAMES)
    h = rbf._median_nearest_distance(centers)
    grid = np.exp(np.linspace(np.log(rbf.AUTO_SIGMA_RANGE[0] * h), np.log(rbf.AUTO_SIGMA_RANGE[1] * h),
                              rbf.AUTO_SIGMA_GRID)) if h > 0 else np.array([1.0])
    n = len(centers)
    rows: list[TuneRow] = []
    for kernel in kernels:
        degree = KERNELS[kernel].min_polynomial if polynomial is None else polynomial
        sigmas = grid if KERNELS[kernel].shaped else [None]
        for sigma in sigmas:
            for smoothing in SMOOTHINGS:
                s = 1.0 if sigma is None else float(sigma)
                refused = None
                try:
                    system = rbf.factor_rbf(centers, kernel=kernel, sigma=s, smoothing=smoothing,
                                            polynomial=degree, names=names, box=box)
                    cond = system.diagnostics.condition_number
                    cost = rbf._rippa(system.matrix, n, gram, m) if n >= 2 else np.inf
                except PsdError as e:
                    refused, cond, cost = e.message.split(":")[0], np.inf, np.inf
                rows.append(TuneRow(kernel, None if sigma is None else float(sigma), smoothing, degree,
                                    float(np.sqrt(cost)) if np.isfinite(cost) else np.inf, float(cond), refused))
    usable = [r for r in rows if r.refused is None and np.isfinite(r.loo_rms)]
    best = min(usable, key=lambda r: (r.loo_rms, r.condition)) if usable else None
    per_example: list[tuple[str, float]] = []
    if best is not None:
        a = rbf.system_matrix(centers, kernel=best.kernel, sigma=best.sigma or 1.0, smoothing=best.smoothing,
                              polynomial=best.polynomial)
        errs = np.sqrt(np.maximum(per_example_loo(a, n, gram, m), 0.0))
        per_example = sorted(zip(names, map(float, errs)), key=lambda t: -t[1])
    n_m = n * m
    zero = float(np.sqrt(max(float(np.trace(gram)), 0.0) / n_m)) if n_m else np.inf
    return TuneResult(rows, best, per_example, zero)
