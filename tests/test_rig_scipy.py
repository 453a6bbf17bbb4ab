"""A rig's correctives, through the file format and the per-frame path, equal scipy's RBFInterpolator.

The oracle is fitted on the same example poses (with the implicit default example) and the same displacements;
the rig's per-frame result is ``pose_space_displacement(ALL_VERTICES, activations, coefficients)`` in float32, the exact sum
the shader evaluates.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator

from rig_factory import write_chain_rig
from viewer.io.rigs import load_rig

# Each case: our kernel, scipy's name, epsilon from sigma, smoothing map (scipy's λ from ours), polynomial degree.
# Our multiquadric sqrt(r²+σ²) is −σ × scipy's −sqrt(1+(r/σ)²), our inverse multiquadric 1/σ × scipy's, our linear
# −1 × scipy's: a constant factor leaves the interpolant unchanged and rescales the smoothing (docs/interpolation.md).
SIGMA = 0.45
CASES = [
    ("gaussian", "gaussian", 1 / (np.sqrt(2) * SIGMA), lambda lam: lam, -1),
    ("gaussian", "gaussian", 1 / (np.sqrt(2) * SIGMA), lambda lam: lam, 1),
    ("multiquadric", "multiquadric", 1 / SIGMA, lambda lam: lam / SIGMA, 0),
    ("inverse_multiquadric", "inverse_multiquadric", 1 / SIGMA, lambda lam: lam * SIGMA, -1),
    ("thin_plate", "thin_plate_spline", 1.0, lambda lam: lam, 1),
    ("linear", "linear", 1.0, lambda lam: lam, 0),
    ("cubic", "cubic", 1.0, lambda lam: lam, 1),
]
#: float32 evaluation of float64-solved coefficients on deltas of ~0.05 m: a few ulps of the coefficient sums.
ATOL_M = 2e-6


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    path = tmp_path_factory.mktemp("rig") / "chain.glb"
    examples = [("bend_40", {"bend": 40.0}), ("bend_110", {"bend": 110.0}), ("twist_m70", {"twist": -70.0}),
                ("twist_80", {"twist": 80.0}), ("tense", {"tension": 0.8}), ("mix", {"bend": 70.0, "twist": 30.0})]
    write_chain_rig(path, examples=examples, seed=3)
    return load_rig(path)


@pytest.mark.parametrize("smoothing", [0.0, 1e-3])
@pytest.mark.parametrize("ours, theirs, epsilon, lam, degree", CASES, ids=[f"{c[0]}-p{c[4]}" for c in CASES])
def test_rig_correctives_equal_scipy(rig, ours, theirs, epsilon, lam, degree, smoothing):
    r = rig.with_solver(kernel=ours, sigma=SIGMA, smoothing=smoothing, polynomial=degree)
    solve = r.solved
    ps = r.pose_space
    v = r.vertex_count
    disp = np.concatenate([np.zeros((1, v, 3)), r.geometry.targets[[e.target for e in ps.examples]]])
    oracle = RBFInterpolator(solve.centers, disp.reshape(len(disp), -1).astype(np.float64), kernel=theirs,
                             epsilon=epsilon, smoothing=lam(smoothing), degree=degree)
    rng = np.random.default_rng(7)
    for _ in range(12):
        pose = {a.name: float(rng.uniform(a.min, a.max)) for a in ps.axes}
        got = r.corrective(pose, mode="psd")
        expected = oracle(ps.normalise(pose)[None])[0].reshape(v, 3)
        np.testing.assert_allclose(got, expected, atol=ATOL_M, err_msg=str(pose))
