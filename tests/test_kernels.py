"""RBF kernels against analytic values, and their definiteness against theory."""

import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from rig_factory import write_chain_rig
from viewer import paths
from viewer.core import kernels, rbf
from viewer.core.kernels import KERNEL_NAMES, KERNELS, kernel_value
from viewer.errors import PsdError
from viewer.io.rigs import load_rig

REPO = Path(__file__).resolve().parents[1]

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


# The table of docs/interpolation.md, written out here: ψ(r; σ) of each kernel name a rig file may give.
DOCUMENTED_PROFILES = {
    "gaussian": lambda r, s: np.exp(-r**2 / (2 * s**2)),
    "inverse_multiquadric": lambda r, s: 1 / np.sqrt(r**2 + s**2),
    "multiquadric": lambda r, s: np.sqrt(r**2 + s**2),
    "linear": lambda r, s: r,
    "thin_plate": lambda r, s: np.where(r > 0, r**2 * np.log(np.where(r > 0, r, 1.0)), 0.0),
    "cubic": lambda r, s: r**3,
}


def test_the_offered_kernels_are_the_documented_ones():
    """What ``--kernel`` and the viewer's menu offer (KERNEL_NAMES) is the table of docs/interpolation.md."""
    text = (REPO / "docs" / "interpolation.md").read_text(encoding="utf-8")
    section = text[text.index("## Kernels"):]
    table = section[:section.index("\n## ", 1)]
    documented = re.findall(r"^\| `(\w+)` \|", table, flags=re.MULTILINE)
    assert sorted(documented) == sorted(KERNEL_NAMES) == sorted(DOCUMENTED_PROFILES)
    assert len(set(KERNEL_NAMES)) == len(KERNEL_NAMES)


@pytest.mark.parametrize("name", KERNEL_NAMES)
def test_every_offered_kernel_loads_from_a_rig_and_solves_with_its_documented_profile(tmp_path, name):
    """A rig file naming the kernel is accepted, and its solve evaluates ψ as the documentation writes it."""
    sigma = 0.6
    path = tmp_path / f"{name}.glb"
    write_chain_rig(path, solver={"method": "rbf", "kernel": name, "sigma": sigma,
                                  "polynomial": max(KERNELS[name].min_polynomial, 0)})
    rig = load_rig(path)
    system = rig.solved.system
    assert rig.solved.settings.kernel == name and system.kernel == name
    u = rig.pose_space.normalise({"bend": 30.0, "twist": -45.0, "tension": 0.25})
    r = np.linalg.norm(u - system.centers, axis=1)
    expected = DOCUMENTED_PROFILES[name](r, sigma)
    got = rbf.rbf_activations(system, u)[:len(r)]
    np.testing.assert_allclose(got, expected, rtol=RTOL_ANALYTIC, atol=1e-300)


def test_the_shader_switch_dispatches_each_id_to_its_kernel():
    """``kernel_value`` in shaders/kernels.glsl switches on ``Kernel.id``: each id reaches the function of its name
    (the last, unconditional return takes the remaining id)."""
    glsl = (paths.shaders_dir() / "kernels.glsl").read_text(encoding="utf-8")
    body = glsl[glsl.index("float kernel_value("):]
    cases = {int(i): f for i, f in re.findall(r"if \(kernel == (\d+)\) return kernel_(\w+)\(", body)}
    fallthrough = re.findall(r"^\s+return kernel_(\w+)\(", body, flags=re.MULTILINE)
    assert len(fallthrough) == 1
    (rest,) = set(range(len(KERNELS))) - set(cases)
    cases[rest] = fallthrough[0]
    assert {k.id: k.name for k in KERNELS.values()} == cases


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
