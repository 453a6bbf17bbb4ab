"""What ``psd`` imports before it does anything: the parser of every command, and ``psd pose``'s path, leave the
renderer, Pillow and the parts of scipy they do not use alone (a 1M-vertex ``psd pose`` is within a few times the
time of reading its file: docs/performance.md, and 0.2-0.5 s of start-up was a third of it).

Oracle: ``sys.modules`` of a fresh interpreter.
"""

from __future__ import annotations

import json
import subprocess
import sys

from viewer import paths

#: Modules no command's parser, and no ``psd pose`` of a file without textures, should import.
HEAVY = ("moderngl", "PIL", "scipy.spatial", "scipy.optimize", "viewer.gpu.renderer", "viewer.core.rig")


def _imported_after(code: str) -> list[str]:
    probe = f"import sys, json\n{code}\nprint(json.dumps(sorted(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_parser_of_every_command_imports_nothing_heavy():
    loaded = _imported_after("from viewer.commands.main import build_parser\nbuild_parser()")
    assert [m for m in HEAVY if m in loaded] == []


def test_posing_a_rig_imports_neither_the_renderer_nor_pillow(tmp_path):
    rig = paths.bundled_rig("arm")
    loaded = _imported_after(f"from viewer.commands.main import main\n"
                             f"assert main(['pose', {str(rig)!r}, '--pose', 'elbow=90', '--vertices', "
                             f"{str(tmp_path / 'v.npy')!r}]) == 0")
    assert [m for m in HEAVY if m in loaded and m != "viewer.core.rig"] == []
