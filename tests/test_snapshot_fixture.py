"""The ``psd_snapshot`` fixture in a TD's own suite, run through pytest's ``pytester`` as a separate session: the
plugin comes from the package's ``pytest11`` entry point, references land in ``__psd_snapshots__/`` beside the test
file, ``--psd-update`` writes them, a change fails with the numbers and the three images, and pytest-xdist shards
work when it is installed."""

from __future__ import annotations

import importlib.util
import shutil

import pytest

from viewer import paths

pytest_plugins = ["pytester"]
pytestmark = pytest.mark.gl

TEST_FILE = '''
def test_bent(psd_snapshot):
    psd_snapshot("arm", pose={"elbow": 110}, name="elbow_110", size="64x48")


def test_figure(psd_snapshot):
    outcome = psd_snapshot("RiggedFigure.glb", animation=0, time=0.25, size=(64, 48), vertices=True)
    assert outcome.case.name == "test_figure"
'''


@pytest.fixture
def suite(pytester, gl):
    shutil.copy(paths.assets_dir() / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb", pytester.path)
    pytester.makepyfile(test_rigs=TEST_FILE)
    return pytester


@pytest.mark.slow
def test_the_fixture_writes_compares_and_reports(suite):
    first = suite.runpytest_subprocess("-p", "no:cacheprovider")
    first.assert_outcomes(failed=2)
    first.stdout.fnmatch_lines(["*no reference*elbow_110.png*pytest --psd-update*"])

    suite.runpytest_subprocess("-p", "no:cacheprovider", "--psd-update").assert_outcomes(passed=2)
    snapshots = suite.path / "__psd_snapshots__"
    assert sorted(p.name for p in snapshots.iterdir()) == ["elbow_110.png", "test_figure.npy", "test_figure.png"]

    suite.runpytest_subprocess("-p", "no:cacheprovider").assert_outcomes(passed=2)

    (suite.path / "test_rigs.py").write_text(TEST_FILE.replace('"elbow": 110', '"elbow": 125'))
    changed = suite.runpytest_subprocess("-p", "no:cacheprovider")
    changed.assert_outcomes(passed=1, failed=1)
    changed.stdout.fnmatch_lines(["*elbow_110*% of pixels differ*"])
    failures = snapshots / "failures"
    assert sorted(p.name for p in failures.iterdir()) == ["elbow_110.actual.png", "elbow_110.diff.png",
                                                          "elbow_110.expected.png"]


@pytest.mark.slow
def test_a_bad_option_fails_the_test_with_one_line(suite):
    suite.makepyfile(test_bad='''
def test_bad(psd_snapshot):
    psd_snapshot("arm", pose={"knee": 3})
''')
    result = suite.runpytest_subprocess("-p", "no:cacheprovider", "test_bad.py")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*psd_snapshot 'test_bad': case 'test_bad': unknown pose axis 'knee'*"])


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("xdist") is None, reason="pytest-xdist is not installed")
def test_shards_under_xdist(suite):
    suite.runpytest_subprocess("-p", "no:cacheprovider", "--psd-update").assert_outcomes(passed=2)
    suite.runpytest_subprocess("-p", "no:cacheprovider", "-n", "2").assert_outcomes(passed=2)
