"""Issue 20, outputs: one path check for every output, run for all outputs of a command before the first is written,
so a refusal leaves nothing behind (the *stray output* class), and names the file system cannot hold refused in one
line (a name longer than 255 bytes was a traceback).

Every test here failed before the fix: a file left behind, a write somewhere else than asked, or a traceback.
"""

from __future__ import annotations

import os
import shutil
import stat

import pytest

from test_reliability_cli import one_error, run
from viewer import paths
from viewer.errors import PsdError
from viewer.io import atomic
from viewer.io.gltf_document import GltfDocument

ARM = paths.bundled_rig("arm")
LONG = "a" * 300


def listing(folder) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# ------------------------------------------------------------------------------ stray output, through the commands
def test_stray_output_pose_writes_neither_output_when_the_second_cannot_be_written(tmp_path, capsys):
    """`pose --vertices A --obj B` exited 2 when B could not be written, but left A."""
    (tmp_path / "a_file").write_text("x")
    code, _, err = run(capsys, "pose", "arm", "--vertices", tmp_path / "A.npy", "--obj", tmp_path / "a_file" / "B.obj")
    line = one_error(code, err)
    assert "(--obj)" in line and "a parent of it is a file" in line
    assert listing(tmp_path) == ["a_file"]


def test_stray_output_pose_refuses_one_file_for_both_outputs(tmp_path, capsys):
    code, _, err = run(capsys, "pose", "arm", "--vertices", tmp_path / "x", "--obj", tmp_path / "x")
    assert "named for two outputs (--vertices and --obj)" in one_error(code, err)
    assert listing(tmp_path) == []


def test_stray_output_check_update_with_a_junit_folder_writes_no_references(tmp_path, capsys):
    """`check --update --junit DIR/` wrote refs/ and then exited 2."""
    manifest = tmp_path / "psd.toml"
    manifest.write_text('[[case]]\nname = "a"\nrig = "arm"\nvertices = true\n')
    code, _, err = run(capsys, "check", manifest, "--update", "--junit", f"{tmp_path}/DIR/")
    line = one_error(code, err)
    assert "(--junit)" in line and "names a folder" in line
    assert listing(tmp_path) == ["psd.toml"]


def test_stray_output_check_refuses_an_unwritable_failures_folder_before_rendering(tmp_path, capsys):
    manifest = tmp_path / "psd.toml"
    manifest.write_text('[[case]]\nname = "a"\nrig = "arm"\n')
    (tmp_path / "fails").write_text("a file, not a folder")
    code, _, err = run(capsys, "check", manifest, "--update", "--out", tmp_path / "fails")
    assert "(--out): it is a file; expected a folder" in one_error(code, err)
    assert listing(tmp_path) == ["fails", "psd.toml"]


def test_stray_output_empty_references_in_a_manifest_is_refused(tmp_path, capsys):
    """`references = ""` wrote the references into the manifest's own folder."""
    manifest = tmp_path / "psd.toml"
    manifest.write_text('[defaults]\nreferences = ""\n[[case]]\nname = "a"\nrig = "arm"\n')
    code, _, err = run(capsys, "check", manifest, "--update")
    line = one_error(code, err)
    assert "references = '': expected a folder name" in line and "/case/0/references" in line
    assert listing(tmp_path) == ["psd.toml"]


def test_stray_output_an_edit_to_a_folder_name_writes_nothing(tmp_path, capsys):
    """`-o newdir/` wrote files `newdir` and `newdir.bin`."""
    rig = tmp_path / "arm.glb"
    shutil.copy(ARM, rig)
    code, _, err = run(capsys, "axis", "add", rig, "t", "--min", "0", "--max", "1", "-o", f"{tmp_path}/newdir/")
    line = one_error(code, err)
    assert "names a folder" in line and "nothing was written" in line
    assert listing(tmp_path) == ["arm.glb"] and rig.read_bytes() == ARM.read_bytes()


def test_stray_output_a_save_checks_every_file_it_writes_first(tmp_path):
    """The document's save: the main file, its side .bin and the probe, before any of them (or a copied image)."""
    doc = GltfDocument(ARM)
    for out, reason in ((tmp_path / "newdir" / "", "names a folder"), (tmp_path / "x.txt", "ending in .glb or .gltf"),
                        (tmp_path / f"{LONG}.gltf", "305 bytes long")):
        with pytest.raises(PsdError, match="nothing was written") as info:
            doc.save(str(out) + (os.sep if out.name == "newdir" else ""))
        assert reason in str(info.value)
    assert listing(tmp_path) == []


def test_stray_output_view_with_an_empty_screenshot_name_is_refused(tmp_path, capsys, monkeypatch):
    """`view --screenshot ''` wrote somewhere else instead of refusing."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    code, _, err = run(capsys, "view", "arm", "--screenshot", "")
    assert "--screenshot '': expected a file name such as out/view.png" in one_error(code, err)
    assert listing(tmp_path) == []


def test_stray_output_view_screenshot_into_a_file_is_refused_before_the_window(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("x")
    from viewer.app import launch

    monkeypatch.setattr(launch, "display_problem", lambda: pytest.fail("the display was tried first"))
    code, _, err = run(capsys, "view", "arm", "--screenshot", "a_file/shot.png")
    assert "(--screenshot): a parent of it is a file" in one_error(code, err)


# ------------------------------------------------------------------------------ the one path check
def test_traceback_an_output_name_longer_than_255_bytes_is_one_line(tmp_path, capsys):
    """An output name longer than 255 bytes crashed the writer (OSError: file name too long)."""
    code, _, err = run(capsys, "pose", "arm", "--vertices", tmp_path / f"{LONG}.npy")
    line = one_error(code, err)
    assert "is 304 bytes long, longer than the 255 bytes a file name may have" in line
    assert listing(tmp_path) == []


def test_a_name_that_just_fits_is_written_with_a_temporary_that_fits_too(tmp_path):
    """The temporary (.NAME.PID.XXXX.tmp) and an edit's probe are longer than NAME: both are shortened to fit."""
    name = "b" * 251 + ".glb"
    atomic.write_bytes_atomic(tmp_path / name, b"data")
    assert listing(tmp_path) == [name]
    GltfDocument(ARM).save(tmp_path / name)
    assert listing(tmp_path) == [name] and GltfDocument(tmp_path / name).doc["extras"]["psd"]


@pytest.mark.parametrize("make, reason", [
    (lambda d: f"{d}/newdir/", "it ends with '/', so it names a folder"),
    (lambda d: d / "folder", "it is a directory"),
    (lambda d: d / "a_file" / "x.png", "a parent of it is a file"),
    (lambda d: d / "a_file" / "deeper" / "x.png", "a parent of it is a file"),
    (lambda d: "", "an empty path"),
    (lambda d: f"{d}/x\0y.png", "NUL character"),
    (lambda d: d / ("c" * 256), "256 bytes long"),
    (lambda d: d / ("d/" * 2100), "longer than the 4096 bytes a path may have"),
])
def test_check_outputs_refuses_each_unwritable_kind_and_creates_nothing(tmp_path, make, reason):
    (tmp_path / "folder").mkdir()
    (tmp_path / "a_file").write_text("x")
    before = listing(tmp_path)
    with pytest.raises(PsdError, match=reason):
        atomic.check_outputs([tmp_path / "fine.png", ("--out", make(tmp_path))])
    assert listing(tmp_path) == before


def test_check_outputs_refuses_a_read_only_file_system(tmp_path, monkeypatch):
    real = os.statvfs

    class ReadOnly:
        def __init__(self, st):
            self.f_flag = st.f_flag | os.ST_RDONLY

    monkeypatch.setattr(atomic.os, "statvfs", lambda p: ReadOnly(real(p)))
    with pytest.raises(PsdError, match="the file system is read-only"):
        atomic.check_outputs([("--out", tmp_path / "missing" / "x.png")])
    assert listing(tmp_path) == []


def test_check_outputs_refuses_a_folder_it_may_not_write(tmp_path, monkeypatch):
    """As root every folder is writable, so the refusal is taken from os.access, as a user without rights sees."""
    monkeypatch.setattr(atomic.os, "access", lambda p, mode: str(p) != str(tmp_path))
    with pytest.raises(PsdError, match="permission denied"):
        atomic.check_outputs([tmp_path / "x.png"])


def test_a_block_device_and_a_socket_are_refused(tmp_path):
    import socket

    sock = tmp_path / "s"
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(sock))
    try:
        with pytest.raises(PsdError, match="it is a socket"):
            atomic.check_outputs([sock])
    finally:
        server.close()
    disks = []
    for entry in os.scandir("/dev") if os.path.isdir("/dev") else []:
        try:
            if stat.S_ISBLK(os.stat(entry.path).st_mode):
                disks.append(entry.path)
        except OSError:  # a dangling link among the devices
            continue
    if disks:  # (a container may have none)
        with pytest.raises(PsdError, match="block device"):
            atomic.check_outputs([disks[0]])


def test_a_fifo_without_a_reader_is_refused_instead_of_hanging(tmp_path, monkeypatch):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    monkeypatch.setattr(atomic, "FIFO_WAIT_SECONDS", 0.0)
    with pytest.raises(PsdError, match="a FIFO that no process opened for reading"):
        atomic.write_bytes_atomic(fifo, b"nobody reads")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_dev_null_may_take_several_outputs():
    atomic.check_outputs([("--vertices", "/dev/null"), ("--obj", "/dev/null")])


def test_staged_outputs_put_all_in_place_or_none(tmp_path):
    (tmp_path / "old.png").write_bytes(b"old")
    names = ["old.png", "new/one.png", "new/two.png"]
    with pytest.raises(KeyboardInterrupt):
        with atomic.StagedOutputs([tmp_path / n for n in names]) as staged:
            staged.write(tmp_path / names[0], b"1")
            staged.write(tmp_path / names[1], b"2")
            raise KeyboardInterrupt  # Ctrl-C before the last one
    assert (tmp_path / "old.png").read_bytes() == b"old" and listing(tmp_path) == ["old.png"]  # "new/" went too
    with atomic.StagedOutputs([tmp_path / n for n in names]) as staged:
        for k, n in enumerate(names):
            staged.write(tmp_path / n, bytes([k]))
    assert [(tmp_path / n).read_bytes() for n in names] == [b"\0", b"\1", b"\2"]
    assert listing(tmp_path) == ["new", "new/one.png", "new/two.png", "old.png"]


def test_staged_outputs_remove_a_dead_writers_temporaries_once(tmp_path):
    dead = tmp_path / ".f_0001.png.999999999.abcd.tmp"
    dead.write_bytes(b"half")
    with atomic.StagedOutputs([tmp_path / f"f_{k:04d}.png" for k in range(3)]) as staged:
        for k in range(3):
            staged.write(tmp_path / f"f_{k:04d}.png", b"x")
    assert not dead.exists() and listing(tmp_path) == ["f_0000.png", "f_0001.png", "f_0002.png"]


@pytest.mark.gl
def test_view_of_a_plain_gltf_without_a_display_says_what_it_drew(tmp_path, capsys, monkeypatch):
    """It said "--sheet needs a rig with examples", an option the user never gave."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    plain = paths.assets_dir() / "samples" / "SimpleMorph" / "glTF" / "SimpleMorph.gltf"
    code, out, err = run(capsys, "view", plain, "--screenshot", tmp_path / "v.png")
    assert code == 0, err
    assert f"rendered SimpleMorph at its rest pose to {tmp_path / 'v.png'} instead of the window (the file has no " \
           "pose-space examples for a contact sheet)" in out and "--sheet" not in out + err
    assert listing(tmp_path) == ["v.png"]


def test_stray_output_pose_writes_a_fifo_first_so_a_fifo_nobody_reads_leaves_nothing(tmp_path, capsys, monkeypatch):
    """Found by the extended fuzz: `--vertices v.npy --obj FIFO` wrote v.npy, then the FIFO (no reader) failed."""
    os.mkfifo(tmp_path / "pipe")
    monkeypatch.setattr(atomic, "FIFO_WAIT_SECONDS", 0.0)
    code, _, err = run(capsys, "pose", "arm", "--vertices", tmp_path / "v.npy", "--obj", tmp_path / "pipe")
    assert "a FIFO that no process opened for reading" in one_error(code, err)
    assert listing(tmp_path) == ["pipe"]


@pytest.mark.parametrize("key, toml", [("references", '[defaults]\nreferences = "{long}"\n[[case]]\nname = "a"'),
                                       ("name", '[[case]]\nname = "{long}"')])
def test_traceback_a_manifest_name_the_file_system_cannot_hold_is_refused_with_its_key(tmp_path, capsys, key, toml):
    """Found by the extended fuzz: a 300-byte references folder raised OSError (file name too long) on reading."""
    manifest = tmp_path / "psd.toml"
    manifest.write_text(toml.format(long="x" * 300) + '\nrig = "arm"\n')
    code, _, err = run(capsys, "check", manifest)
    line = one_error(code, err)
    assert f"/case/0/{key}" in line and "longer than the 255 bytes a file name may have" in line


def test_stray_output_a_refused_edit_into_a_new_folder_leaves_no_folder(tmp_path):
    """Found by the long fuzz campaign: `example add ... -o sub/out.glb` refused by its solve left the folder sub/
    that its probe was written into."""
    def refuse(probe):
        raise PsdError("the solve would be meaningless")

    with pytest.raises(PsdError, match="the solve would be meaningless; nothing was written"):
        GltfDocument(ARM).save(tmp_path / "sub" / "deeper" / "out.glb", check=refuse)
    assert listing(tmp_path) == []


@pytest.mark.parametrize("obj", ["pipe", "b" * 250 + ".obj"], ids=["a FIFO nobody reads", "texture names too long"])
def test_stray_output_a_textured_obj_that_fails_leaves_neither_its_mtl_nor_its_textures(tmp_path, capsys, monkeypatch,
                                                                                         obj):
    """Found by the long fuzz campaign: `pose --obj FIFO` on a textured mesh wrote FIFO.mtl and FIFO_texture_0.png,
    then the OBJ (nobody reading the FIFO) failed; a 250-byte OBJ name fits but its texture's name does not."""
    os.mkfifo(tmp_path / "pipe")
    monkeypatch.setattr(atomic, "FIFO_WAIT_SECONDS", 0.0)
    textured = paths.assets_dir() / "samples" / "MorphPrimitivesTest" / "glTF-Binary" / "MorphPrimitivesTest.glb"
    code, _, err = run(capsys, "pose", textured, "--obj", tmp_path / obj, "--vertices", tmp_path / "v.npy")
    assert "cannot write" in one_error(code, err)
    assert listing(tmp_path) == ["pipe"]
