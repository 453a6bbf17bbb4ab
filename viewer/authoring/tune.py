"""``psd tune``: leave-one-out tables per kernel, the best setting, and (``write``) storing it."""

from __future__ import annotations

import numpy as np

from viewer.authoring.document import open_document, pose_space_json
from viewer.errors import PsdError


def tune_text(path, *, kernels=None, write: bool = False, out=None) -> str:
    """``psd tune``: the leave-one-out table per kernel, the per-example errors, the best setting (``--write``
    stores it)."""
    from viewer.core.solve import basis_examples, example_gram
    from viewer.core.tuning import SMOOTHINGS, tune
    from viewer.io.rigs import load_rig

    rig = load_rig(str(path))
    if rig.pose_space is None or not rig.pose_space.examples:
        raise PsdError("this rig has no examples to tune", file=str(path), pointer="/extras/psd/examples")
    centers, names, targets = basis_examples(rig.pose_space)
    gram, m = example_gram(rig.geometry, targets)
    lo, hi = rig.pose_space.box()
    result = tune(centers, names, gram, m, kernels=kernels,
                  box=(np.minimum(lo, centers.min(axis=0)), np.maximum(hi, centers.max(axis=0))))
    lines = [f"leave-one-out RMS error (scene units, every vertex coordinate) of {len(names)} examples "
             f"(with the default pose); columns: smoothing; condition number at smoothing 0 in brackets"]
    for kernel in dict.fromkeys(r.kernel for r in result.rows):
        rows = [r for r in result.rows if r.kernel == kernel]
        lines.append(f"{kernel} (polynomial {rows[0].polynomial}):")
        lines.append("  sigma      " + "".join(f"{s:>12g}" for s in SMOOTHINGS))
        for sigma in dict.fromkeys(r.sigma for r in rows):
            cells = [r for r in rows if r.sigma == sigma]
            text = "".join(f"{'refused' if c.refused else ('-' if not np.isfinite(c.loo_rms) else f'{c.loo_rms:.4g}'):>12}"
                           for c in cells)
            cond = cells[0].condition
            label = "-" if sigma is None else f"{sigma:.4g}"
            lines.append(f"  {label:<10} {text}   ({cond:.2g})" if np.isfinite(cond) else f"  {label:<10} {text}")
    if result.best is None:
        lines.append("no setting gives a defined leave-one-out error")
        return "\n".join(lines)
    b = result.best
    lines.append(f"predicting zero (no interpolation): LOO RMS {result.zero_rms:.4g}")
    setting = (f"kernel {b.kernel}, sigma {f'{b.sigma:.4g}' if b.sigma is not None else '-'}, smoothing "
               f"{b.smoothing:g}, polynomial {b.polynomial}")
    lines.append(f"lowest: {setting}: LOO RMS {b.loo_rms:.4g} (condition {b.condition:.3g})")
    lines.append("per example at that setting (the error of predicting it from the others), worst first:")
    lines += [f"  {n}: {e:.4g}" for n, e in result.per_example]
    if not result.informative:
        lines.append("no setting predicts a left-out example clearly better than zero: the examples do not predict "
                     "one another (too few, or independent shapes), so leave-one-out cannot choose a setting; keep "
                     "the current one" + (" (nothing written)" if write else ""))
        return "\n".join(lines)
    lines.append(f"best: {setting}")
    if write:
        doc = open_document(path)
        psd = pose_space_json(doc, rig.scene, create=False)
        solver = dict(psd.get("solver") or {})
        solver.update(method="rbf", kernel=b.kernel, smoothing=b.smoothing, polynomial=b.polynomial)
        if b.sigma is not None:
            solver["sigma"] = b.sigma
        psd["solver"] = solver
        lines.append(f"wrote {doc.save(out, check=lambda probe: load_rig(str(probe)).solved)}: extras.psd.solver")
    return "\n".join(lines)

