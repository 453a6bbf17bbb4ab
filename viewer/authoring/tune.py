"""``psd tune``: leave-one-out tables per kernel, the best setting, and (``write``) storing it."""

from __future__ import annotations

import numpy as np

from viewer.authoring.document import RigEdit


def tune_text(path, *, kernels=None, write: bool = False, out=None, driver: str | None = None) -> str:
    """``psd tune``: per driver (every one, or ``driver``), the leave-one-out table per kernel, the per-example
    errors, the best setting (``--write`` stores it in that driver's solver)."""
    edit = RigEdit(path, out=out, require="examples")
    ps = edit.rig.pose_space
    chosen = [k for k, d in enumerate(ps.drivers) if driver is None or d.name == driver]
    if not chosen:
        ps.driver(driver)  # the unknown-driver error, with the list
    sections, written = [], False
    for k in chosen:
        text, best = _tune_driver(edit.rig, k, kernels=kernels, write=write)
        if len(ps.drivers) > 1:
            text = f"driver {ps.drivers[k].name}:\n" + text
        sections.append(text)
        if best is not None:
            solver = edit.json.drivers()[k].get("solver")
            solver = dict(solver) if isinstance(solver, dict) else {}
            solver.update(method="rbf", kernel=best.kernel, smoothing=best.smoothing, polynomial=best.polynomial)
            if best.sigma is not None:
                solver["sigma"] = best.sigma
            edit.json.drivers()[k]["solver"] = solver
            written = True
    text = "\n".join(sections)
    if write and not written:
        edit.require_solvable("psd tune --write stored no setting, so the rig still does not solve (psd tune "
                              "without --write prints the table)")
    if written:
        where = "extras.psd.solver" if len(ps.drivers) == 1 else \
            "the solver of driver(s) " + ", ".join(ps.drivers[k].name for k in chosen)
        text += f"\nwrote {edit.save()}: {where}"
    return text


def _tune_driver(rig, index: int, *, kernels, write: bool):
    """The table of driver ``index`` and, with ``write`` and an informative best, the setting to store."""
    from viewer.core.solve import basis_examples, example_gram
    from viewer.core.tuning import SMOOTHINGS, tune

    space = rig.pose_space.driver_space(index)
    centers, names, targets = basis_examples(space)
    if len(centers) < 2:
        return (f"leave-one-out needs at least two examples with the default pose; this driver has {len(names)} "
                f"({', '.join(names)}): nothing to tune" + (" (nothing written)" if write else "")), None
    gram, m = example_gram(rig.geometry, targets)
    lo, hi = space.box()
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
        return "\n".join(lines), None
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
        return "\n".join(lines), None
    lines.append(f"best: {setting}")
    return "\n".join(lines), (b if write else None)
