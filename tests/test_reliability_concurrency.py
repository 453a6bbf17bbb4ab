"""Issue 20, concurrent edits: two editing commands on one rig at the same time (a CLI edit while the viewer's live
link writes) must not lose either edit silently. ``GltfDocument.save`` refuses a file that changed since the
document read it, and does its check and its write under a lock on the folder, so of two edits one lands and the
other is refused with a message saying so (or both land, one after the other).

Two real processes each run a ``psd`` command in-process; each is held just before its save until the test lets
it go (a file appears), so both have read the rig before either writes: the interleaving that lost an edit.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from viewer import paths

ROOT = Path(__file__).resolve().parent.parent
ARM = paths.bundled_rig("arm")
CHANGED = "changed since this edit read it (another edit, or the viewer's live link, wrote it meanwhile): nothing " \
          "was written, so that edit is kept; run this edit again on the new file"

#: A child: GltfDocument.save waits for GO before saving (after saying READY), then ``psd ARGV`` runs in-process,
#: or, for a dict, what the viewer's live link runs on a saved sculpt (``example_add(..., replace=True)``).
CHILD = r"""
import contextlib, io, json, sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
ready, go, argv = Path(sys.argv[2]), Path(sys.argv[3]), json.loads(sys.argv[4])
from viewer.io import gltf_document
save = gltf_document.GltfDocument.save
def held(self, *args, **kwargs):
    ready.write_text("read")
    deadline = time.monotonic() + 120
    while not go.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    return save(self, *args, **kwargs)
gltf_document.GltfDocument.save = held
err = io.StringIO()
if isinstance(argv, dict):
    from viewer.authoring.examples import example_add
    from viewer.errors import PsdError
    try:
        example_add(argv["rig"], argv["name"], argv["pose"], argv["sculpt"], replace=True)
        code = 0
    except PsdError as e:
        code = 2
        err.write(f"psd: error: {e}\n")
else:
    from viewer.commands.main import main
    with contextlib.redirect_stderr(err):
        code = main(argv)
print(json.dumps({"code": code, "stderr": err.getvalue()}))
"""


def start(tmp_path, name, argv):
    ready, go = tmp_path / f"{name}.ready", tmp_path / f"{name}.go"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(ROOT), str(ready), str(go), json.dumps(argv)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    return child, ready, go


def wait_for(path: Path, child) -> None:
    deadline = time.monotonic() + 120  # a guard against a hang, not a timing assertion
    while not path.exists():
        assert child.poll() is None, child.communicate()
        assert time.monotonic() < deadline, f"{path.name} never appeared"
        time.sleep(0.02)


def finish(child) -> dict:
    out, err = child.communicate(timeout=120)
    assert child.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def axes(rig) -> set[str]:
    """The axis names of the rig as the loader reads it (whatever the format version the edit wrote)."""
    from viewer.io.rigs import load_rig

    return {a.name for a in load_rig(str(rig)).pose_space.axes}


def axis_add(rig, name):
    return ["axis", "add", str(rig), name, "--min", "0", "--max", "1"]


@pytest.mark.slow
@pytest.mark.parametrize("order", ["together", "one after the other"])
def test_two_concurrent_edits_of_one_rig_never_lose_one_silently(tmp_path, order):
    rig = tmp_path / "rig.glb"
    shutil.copy(ARM, rig)
    children = {name: start(tmp_path, name, axis_add(rig, name)) for name in ("first", "second")}
    for child, ready, _ in children.values():
        wait_for(ready, child)  # both have read the rig and made their edit
    results = {}
    if order == "together":
        for _, _, go in children.values():
            go.write_text("go")
        results = {name: finish(child) for name, (child, _, _) in children.items()}
    else:
        for name, (child, _, go) in children.items():
            go.write_text("go")
            results[name] = finish(child)
    landed = [name for name, r in results.items() if r["code"] == 0]
    refused = [name for name, r in results.items() if r["code"] != 0]
    assert len(landed) == 1 and len(refused) == 1, results  # both read the same version: one must give way
    line = results[refused[0]]["stderr"].strip()
    assert results[refused[0]]["code"] == 2 and line.count("\n") == 0 and f"rig.glb {CHANGED}" in line
    assert axes(rig) == {"elbow", "twist", landed[0]}
    if order == "one after the other":
        assert landed == ["first"]


@pytest.mark.slow
def test_a_cli_edit_while_the_viewer_live_link_writes_is_kept_and_the_live_link_refused(tmp_path):
    """The live link re-imports a saved sculpt (example_add with replace=True) while `psd axis add` edits the rig:
    the CLI's edit lands; the live link, which read the rig before it, is refused instead of writing it back."""
    import numpy as np

    from viewer.io.rigs import load_rig

    rig = tmp_path / "rig.glb"
    shutil.copy(ARM, rig)
    loaded = load_rig(str(rig))
    name = loaded.example_names[0]
    pose = loaded.example_pose(name)
    np.save(tmp_path / "sculpt.npy", loaded.deform(pose, mode="psd").astype(np.float64) + 1e-3)
    child, ready, go = start(tmp_path, "viewer", {"rig": str(rig), "name": name, "pose": pose,
                                                  "sculpt": str(tmp_path / "sculpt.npy")})
    wait_for(ready, child)  # the live link has read the rig and made its edit
    cli = subprocess.run([sys.executable, "-m", "viewer", *axis_add(rig, "extra")], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert cli.returncode == 0, cli.stderr
    go.write_text("go")
    result = finish(child)
    assert result["code"] == 2 and f"rig.glb {CHANGED}" in result["stderr"]
    assert axes(rig) == {"elbow", "twist", "extra"}


def test_a_document_refuses_to_write_over_a_file_changed_since_it_read_it(tmp_path):
    """The same check in one process (the quick lane): two documents of one file; the second save gives way."""
    from viewer.errors import PsdError
    from viewer.io.gltf_document import GltfDocument

    rig = tmp_path / "rig.glb"
    shutil.copy(ARM, rig)
    first, second = GltfDocument(rig), GltfDocument(rig)
    first.doc["asset"]["copyright"] = "first"
    second.doc["asset"]["copyright"] = "second"
    first.save()
    first.doc["asset"]["generator"] = "saved twice"
    first.save()  # its own write is not a change by someone else
    with pytest.raises(PsdError, match=re.escape(f"rig.glb {CHANGED}")):
        second.save()
    assert GltfDocument(rig).doc["asset"]["copyright"] == "first"
    second.save(tmp_path / "elsewhere.glb")  # written elsewhere (-o), nothing is overwritten: allowed
    assert GltfDocument(tmp_path / "elsewhere.glb").doc["asset"]["copyright"] == "second"


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="fork is POSIX")
def test_a_process_forked_after_the_worker_pool_ran_has_a_pool_of_its_own():
    """A child forked after the parent spread work over its threads (a harness that loads a large rig first, a
    ``fork`` start method) has none of those threads: the parent's pool would wait for them forever."""
    import os

    import numpy as np

    from viewer.core import geometry

    rows = np.arange(4 * (geometry.RANGE_PARALLEL_MIN // 2), dtype=np.float32).reshape(4, -1)
    expected = (rows.min(axis=1).tolist(), rows.max(axis=1).tolist())
    assert [x.tolist() for x in geometry.row_ranges(rows)] == list(expected)  # the pool made and used here
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: the same work through its own pool
        try:
            got = [x.tolist() for x in geometry.row_ranges(rows)] == list(expected)
            os.write(write_fd, b"ok" if got else b"wrong")
        finally:
            os._exit(0)
    os.close(write_fd)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        done, _ = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.01)
    else:
        os.kill(pid, 9)
        os.waitpid(pid, 0)
        pytest.fail("the forked child waited for its parent's worker threads")
    assert os.read(read_fd, 16) == b"ok"
    os.close(read_fd)
