"""docs/architecture.md's import rules, enforced on every import of every module, including those inside functions
(a lazy import is still a dependency)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "viewer"
STDLIB = {"__future__", "abc", "argparse", "ast", "base64", "binascii", "collections", "concurrent", "contextlib",
          "copy", "dataclasses", "enum", "errno", "functools", "glob", "hashlib", "importlib", "inspect", "io",
          "itertools", "json", "logging", "math", "multiprocessing", "os", "pathlib", "platform", "queue", "random",
          "re", "resource", "shutil", "signal", "stat", "string", "struct", "subprocess", "sys", "tempfile",
          "textwrap", "threading", "time", "tomllib", "traceback", "types", "typing", "urllib", "uuid", "warnings",
          "xml", "zlib", "datetime", "fnmatch", "gc", "heapq", "numbers", "operator", "pickle", "selectors",
          "socket", "statistics", "tracemalloc", "weakref", "zipfile", "getpass", "locale", "shlex"}

# package -> what its modules may import (top-level names, or viewer subpackages/modules)
ALLOWED = {
    "viewer.core": {"numpy", "scipy", "threadpoolctl", "viewer.core", "viewer.errors"},
    "viewer.io": {"numpy", "PIL", "viewer.core", "viewer.errors", "viewer.paths", "viewer.io"},
    "viewer.gpu": {"numpy", "moderngl", "viewer.core", "viewer.io", "viewer.compose", "viewer.options",
                   "viewer.errors", "viewer.paths", "viewer.gpu"},
    "viewer.compose": {"numpy", "PIL", "viewer.core", "viewer.errors"},
    "viewer.options": {"numpy", "viewer.core", "viewer.errors"},
    "viewer.requests": {"numpy", "viewer.errors"},
    "viewer.imagediff": {"numpy"},
    "viewer.errors": set(),
    "viewer.paths": set(),
}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path, here: str | None = None) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file, at any depth (``here``: the module's name)."""
    out = []
    tree = ast.parse(path.read_text(), filename=str(path))
    here = here or module_name(path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")[: len(here.split(".")) - node.level + (1 if path.name == "__init__.py" else 0)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            if node.level and not node.module:  # "from . import rbf" imports the sibling module
                out += [(node.lineno, f"{name}.{alias.name}") for alias in node.names]
                continue
            out.append((node.lineno, name))
            if name == "viewer":  # "from viewer import paths" imports viewer.paths
                out += [(node.lineno, f"viewer.{alias.name}") for alias in node.names]
    return out


def allowed(rule: set[str], name: str) -> bool:
    if name.split(".")[0] in STDLIB:
        return True
    if name == "viewer":
        return True  # the package itself (from viewer import paths): the submodule is checked separately
    return any(name == r or name.startswith(r + ".") for r in rule)


MODULES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=[module_name(p) for p in MODULES])
def test_imports_point_one_way(path):
    name = module_name(path)
    rule = next((r for prefix, r in ALLOWED.items() if name == prefix or name.startswith(prefix + ".")), None)
    if rule is None:
        return  # viewer.app, viewer.cli, viewer.info: the top of the graph may import everything
    bad = [(line, mod) for line, mod in imports(path) if not allowed(rule, mod)]
    assert not bad, f"{name} imports {', '.join(f'{m} (line {ln})' for ln, m in bad)}, against docs/architecture.md"


def test_only_the_app_imports_the_window_toolkits():
    for path in MODULES:
        name = module_name(path)
        if name.startswith("viewer.app"):
            continue
        window = [(ln, m) for ln, m in imports(path) if m.split(".")[0] in ("glfw", "imgui_bundle")]
        assert not window, f"{name} imports {window}: only viewer.app may import glfw / imgui_bundle"


def test_one_place_creates_contexts_and_one_loads_shaders():
    for path in MODULES:
        text = path.read_text()
        name = module_name(path)
        if "create_context(" in text:
            assert name == "viewer.gpu.context", f"{name} creates a GL context; only viewer.gpu.context may"
        if "shaders_dir()" in text:
            assert name in ("viewer.gpu.shaders", "viewer.paths"), f"{name} reads shader files"


def test_the_rules_catch_a_lazy_import(tmp_path):
    """The checker itself: an import inside a function counts."""
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    import moderngl\n    from viewer.io import gltf\n    from . import rbf\n")
    found = [m for _, m in imports(probe, "viewer.core.probe")]
    assert found == ["moderngl", "viewer.io", "viewer.core.rbf"]
    assert not allowed(ALLOWED["viewer.core"], "moderngl") and not allowed(ALLOWED["viewer.core"], "viewer.io")
