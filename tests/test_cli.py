"""The ``psd`` command line: outputs equal the library's, bad input is one line on stderr with exit status 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from rig_factory import write_chain_rig
from viewer.commands.main import main
from viewer.io.rigs import load_rig


@pytest.fixture
def rig_path(tmp_path):
    path = tmp_path / "chain.glb"
    write_chain_rig(path)
    return path


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_pose_writes_what_the_rig_computes(rig_path, tmp_path, capsys):
    out = tmp_path / "v.npy"
    code, _, err = run(capsys, "pose", rig_path, "--pose", "bend=45", "--pose", "twist=-30", "--vertices", out)
    assert code == 0, err
    v = np.load(out)
    assert v.dtype == np.float32 and v.shape == (72, 3)
    np.testing.assert_array_equal(v, load_rig(rig_path).deform({"bend": 45, "twist": -30}, mode="psd"))


def test_pose_solver_overrides_and_modes(rig_path, tmp_path, capsys):
    out = tmp_path / "v.npy"
    rig = load_rig(rig_path)
    cases = [
        (["--mode", "ssd"], rig.deform({"bend": 80}, mode="ssd")),
        (["--kernel", "thin_plate", "--polynomial", "1"],
         rig.with_solver(kernel="thin_plate", polynomial=1).deform({"bend": 80})),
        (["--method", "shepard", "--power", "3"], rig.with_solver(method="shepard", power=3.0).deform({"bend": 80})),
        (["--weighted"], rig.with_solver(weighted=True).deform({"bend": 80})),
        (["--sigma", "auto"], rig.with_solver(sigma="auto").deform({"bend": 80})),
        (["--mode", "blend", "--weights", "0,1,0,0"], rig.deform({"bend": 80}, mode="blend", weights=[0, 1, 0, 0])),
    ]
    for extra, expected in cases:
        code, _, err = run(capsys, "pose", rig_path, "--pose", "bend=80", *extra, "--vertices", out)
        assert code == 0, (extra, err)
        np.testing.assert_array_equal(np.load(out), expected, err_msg=str(extra))


def test_example_option(rig_path, tmp_path, capsys):
    out = tmp_path / "v.npy"
    assert run(capsys, "pose", rig_path, "--example", "bend_120", "--vertices", out)[0] == 0
    np.testing.assert_array_equal(np.load(out), load_rig(rig_path).deform({"bend": 120}))


@pytest.mark.parametrize("argv, needle", [
    (["pose", "{rig}", "--pose", "elbow=3", "--vertices", "{out}"], "unknown pose axis 'elbow'"),
    (["pose", "{rig}", "--pose", "bend", "--vertices", "{out}"], "AXIS=VALUE"),
    (["pose", "{rig}", "--pose", "bend=abc", "--vertices", "{out}"], "not a number"),
    (["pose", "{rig}", "--example", "nope", "--vertices", "{out}"], "unknown example 'nope'"),
    (["pose", "{rig}", "--sigma", "wide", "--vertices", "{out}"], "--sigma"),
    (["pose", "{rig}", "--sigma", "-2", "--vertices", "{out}"], "sigma"),
    (["pose", "{rig}", "--mode", "blend", "--weights", "1,2", "--vertices", "{out}"], "4 morph targets"),
    (["pose", "{rig}", "--animation", "walk", "--vertices", "{out}"], "unknown animation 'walk'"),
    (["pose", "{missing}", "--vertices", "{out}"], "missing.glb"),
    (["pose", "{rig}"], "--vertices"),
    (["info", "{garbage}"], "garbage.glb"),
])
def test_bad_input_is_one_line_and_status_2(rig_path, tmp_path, capsys, argv, needle):
    garbage = tmp_path / "garbage.glb"
    garbage.write_bytes(b"glTF\x02\x00\x00\x00junk")
    subs = {"rig": rig_path, "out": tmp_path / "o.npy", "missing": tmp_path / "missing.glb", "garbage": garbage}
    argv = [a.format(**subs) for a in argv]
    try:
        code, out, err = run(capsys, *argv)
    except SystemExit as e:  # argparse usage errors exit from inside parse_args
        code = e.code
        out, err = capsys.readouterr()
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err


def test_info_reports_the_solve(rig_path, capsys):
    code, out, _ = run(capsys, "info", rig_path, "--sigma", "auto")
    assert code == 0
    for needle in ("pose space: 3 axes, 4 examples", "axis bend: [0, 120]", "example twist_90", "condition number",
                   "leave-one-out", "correctives:", "MiB"):
        assert needle in out, needle


@pytest.mark.slow
def test_module_entry_point_runs(rig_path):
    res = subprocess.run([sys.executable, "-m", "viewer", "info", str(rig_path)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert "pose space" in res.stdout


def test_info_describes_a_valid_file_without_a_mesh(tmp_path, capsys):
    """glTF-Validator's valid skin twin has a skin but no mesh: info describes it; pose has nothing to write."""
    from pathlib import Path

    path = Path(__file__).parent / "data" / "invalid" / "skin" / "valid.gltf"
    code, out, _ = run(capsys, "info", path)
    assert code == 0
    for needle in ("meshes: 0", "skin 0:", "3 joints", "deformed node: none", "IBM_NO_DATA"):
        assert needle in out, needle
    code, _, err = run(capsys, "pose", path, "--vertices", tmp_path / "v.npy")
    assert code == 2 and "no mesh to deform" in err and str(path) in err


@pytest.mark.slow
def test_info_into_a_closed_pipe_is_quiet(rig_path):
    """`psd info RIG | head -1`: no BrokenPipeError traceback when the reader leaves early."""
    proc = subprocess.Popen([sys.executable, "-m", "viewer", "info", str(rig_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before the first line is written
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert "Traceback" not in err, err


def test_the_command_table_lists_what_each_command_registers():
    """``psd --help`` lists the commands from main's table without importing their modules: the table's help
    line of each is the one its module registers, in the same order."""
    from viewer.commands.main import COMMANDS, build_parser

    def listed(parser):
        sub = next(a for a in parser._actions if a.dest == "command")
        return [(a.dest, a.help) for a in sub._choices_actions]

    full = listed(build_parser())
    assert full == [(m.rpartition(".")[2], h) for m, h in COMMANDS.items()]
    assert listed(build_parser("pose")) == full


def test_a_command_imports_no_other_command_module(tmp_path):
    """Oracle: ``sys.modules`` of a fresh interpreter after ``psd pose`` and after ``psd info``."""
    import json

    from viewer import paths
    from viewer.commands.main import COMMANDS

    rig = str(paths.bundled_rig("arm"))
    for argv, own in ((["pose", rig, "--vertices", str(tmp_path / "v.npy")], "pose"), (["info", rig], "info")):
        probe = (f"import sys, json\nfrom viewer.commands.main import main\nassert main({argv!r}) == 0\n"
                 f"print(json.dumps(sorted(sys.modules)))")
        done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
        loaded = set(json.loads(done.stdout.strip().splitlines()[-1]))
        others = {f"viewer.commands.{m}" for m in COMMANDS if m.rpartition(".")[2] != own}
        assert loaded & others == set(), argv[0]
