"""The ``psd_snapshot`` pytest fixture: render regression tests of a rig inside a TD's own test suite.

Registered through the ``pytest11`` entry point of the package, so installing psd-viewer is enough::

    def test_knee(psd_snapshot):
        psd_snapshot("rig.glb", pose={"knee": 90}, name="knee_90")

The keywords are a ``psd check`` case's (``viewer.commands.manifest``: pose, example, animation, time, joints, mode, solver,
weights, compare, heatmap, wireframe, label, vertices, size, threshold, max_fraction, vertex_tolerance, camera,
target), with the same comparison and tolerances. References live in ``__psd_snapshots__/`` beside the test file;
``pytest --psd-update`` writes them. A failing comparison writes ``NAME.actual.png``, ``NAME.expected.png`` and
``NAME.diff.png`` to ``__psd_snapshots__/failures/``. Each call renders in its own headless context and writes only
its own files, so ``pytest -n`` (pytest-xdist) can shard a rig library across workers.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

SNAPSHOT_FOLDER = "__psd_snapshots__"
FAILURE_FOLDER = "failures"


def pytest_addoption(parser):
    group = parser.getgroup("psd", "pose-space deformation snapshots (psd-viewer)")
    group.addoption("--psd-update", action="store_true", default=False,
                    help="write the psd_snapshot references instead of comparing with them")


def _default_name(node_name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", node_name).strip("_.") or "snapshot"


@pytest.fixture
def psd_snapshot(request):
    """``psd_snapshot(rig, *, name=None, **case)``: render ``rig`` as a ``psd check`` case and compare it with its
    reference (``pytest --psd-update`` writes it). Returns the ``viewer.commands.check.Outcome``; a difference or a
    missing reference fails the test with the numbers."""
    from viewer.commands import check, manifest
    from viewer.errors import PsdError

    update = bool(request.config.getoption("--psd-update"))
    test_file = Path(str(request.node.fspath))
    folder = test_file.parent / SNAPSHOT_FOLDER
    used: set[str] = set()

    def snapshot(rig, *, name: str | None = None, **options):
        name = name or _default_name(request.node.name)
        if name in used:
            pytest.fail(f"psd_snapshot name {name!r} used twice in one test: give each call its own name")
        used.add(name)
        table = {"name": name, "rig": str(rig), **options}
        if "size" in table and isinstance(table["size"], tuple):
            table["size"] = f"{table['size'][0]}x{table['size'][1]}"
        error = None
        try:
            case = manifest.parse_case(manifest.Manifest(test_file), table, {"references": str(folder)},
                                       test_file.parent, f"psd_snapshot {name}")
            rigs = check.RigCache()
            rig_obj = rigs.get(case)
            request_ = check.resolve_request(rig_obj, case)
            vertices = None
            if case.vertices:
                vertices = rig_obj.deform(**request_)  # the same request psd check deforms
            cameras = check.fit_cameras([case], rigs)
            image = check.render_cases([case], cameras)[case.name]
        except PsdError as e:
            error = f"psd_snapshot {name!r}: {e}"
        if error is not None:
            pytest.fail(error, pytrace=False)
        outcome = check.compare_case(case, image, vertices, update=update, out_dir=folder / FAILURE_FOLDER)
        if outcome.status == "missing":
            pytest.fail(f"psd_snapshot {name!r}: {outcome.message.replace('psd check', 'pytest')} "
                        "(pytest --psd-update writes it)", pytrace=False)
        if outcome.status == "fail":
            pytest.fail(f"psd_snapshot {name!r}: {outcome.message}; images in {folder / FAILURE_FOLDER}",
                        pytrace=False)
        return outcome

    return snapshot
