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
          "socket", "statistics", "tracemalloc", "weakref", "zipfile", "getpass", "locale", "shlex", "fcntl",
          "msvcrt", "errno", "mmap", "tarfile"}

# package or module -> what its modules may import (top-level names, or viewer subpackages/modules). Every module of
# the package falls under exactly one rule (the longest prefix): a module without one fails
# test_every_module_has_a_rule.
ALLOWED = {
    "viewer": set(),  # the package's docstring and version
    "viewer.errors": set(),
    "viewer.paths": set(),
    "viewer.core": {"numpy", "scipy", "threadpoolctl", "viewer.core", "viewer.errors"},
    "viewer.io": {"numpy", "PIL", "viewer.core", "viewer.errors", "viewer.paths", "viewer.io"},
    # psd export to USD: Pixar's usd-core (the optional extra psd-viewer[usd]), imported only where the stage is made
    "viewer.io.usd_export": {"numpy", "PIL", "pxr", "viewer.core", "viewer.errors", "viewer.paths", "viewer.io"},
    "viewer.authoring": {"numpy", "scipy", "viewer.core", "viewer.io", "viewer.errors", "viewer.paths",
                         "viewer.authoring"},
    "viewer.gpu": {"numpy", "moderngl", "viewer.core", "viewer.io", "viewer.errors", "viewer.paths", "viewer.gpu"},
    "viewer.app": {"numpy", "moderngl", "glfw", "imgui_bundle", "viewer.core", "viewer.io", "viewer.authoring",
                   "viewer.gpu", "viewer.errors", "viewer.paths", "viewer.app"},
    # the top of the graph: the commands may use every layer (and the peers they are benchmarked against)
    "viewer.commands": {"numpy", "scipy", "PIL", "moderngl", "py_dem_bones", "viewer.core", "viewer.io",
                        "viewer.authoring", "viewer.gpu", "viewer.app", "viewer.errors", "viewer.paths",
                        "viewer.commands"},
    # the entry points
    "viewer.__main__": {"viewer.commands"},
    "viewer.pytest_plugin": {"pytest", "viewer.commands", "viewer.errors"},
}
#: Only these may import viewer.commands (the entry points and the pytest plugin), besides the commands themselves.
COMMAND_IMPORTERS = ("viewer.__main__", "viewer.pytest_plugin")


def rule_of(name: str) -> str | None:
    """The rule a module falls under: the longest prefix of ``ALLOWED`` that is the module or a package above it."""
    matches = [prefix for prefix in ALLOWED if name == prefix or name.startswith(prefix + ".")]
    matches = [m for m in matches if m != "viewer" or name == "viewer"]  # the package rule is for __init__ only
    return max(matches, key=len, default=None)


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
    rule = rule_of(name)
    assert rule is not None, f"{name} has no import rule in tests/test_layering.py (and docs/architecture.md)"
    bad = [(line, mod) for line, mod in imports(path) if not allowed(ALLOWED[rule], mod)]
    assert not bad, f"{name} imports {', '.join(f'{m} (line {ln})' for ln, m in bad)}, against docs/architecture.md"


def test_every_module_has_a_rule():
    assert not [module_name(p) for p in MODULES if rule_of(module_name(p)) is None]


def test_nothing_imports_the_commands_but_the_entry_points():
    for path in MODULES:
        name = module_name(path)
        if name.startswith("viewer.commands") or name in COMMAND_IMPORTERS:
            continue
        found = [(ln, m) for ln, m in imports(path) if m == "viewer.commands" or m.startswith("viewer.commands.")]
        assert not found, f"{name} imports {found}: only the entry points and the pytest plugin may"


def _graph() -> dict[str, set[str]]:
    """Module -> the viewer modules it imports (at any depth), packages resolved to their ``__init__``."""
    names = {module_name(p) for p in MODULES}
    graph: dict[str, set[str]] = {}
    for path in MODULES:
        name = module_name(path)
        targets = set()
        for _, mod in imports(path):
            while mod and mod not in names:  # "viewer.core.rig.Rig"-style names never occur, but "from a import b"
                mod = mod.rpartition(".")[0]
            if mod and mod != name and mod != "viewer":
                targets.add(mod)
        graph[name] = targets
    return graph


def test_the_import_graph_has_no_circle():
    """No module reaches itself through the imports of others, lazy ones included (check.py <-> cli.py was one)."""
    graph = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            circle = visit(n)
            assert circle is None, "import circle: " + " -> ".join(circle)


def test_the_checks_catch_a_circle_and_a_module_without_a_rule():
    """The checkers themselves: a module outside every rule, and an upward import, are found."""
    assert rule_of("viewer.newthing") is None
    assert rule_of("viewer.commands.render") == "viewer.commands" and rule_of("viewer") == "viewer"
    assert not allowed(ALLOWED["viewer.gpu"], "viewer.commands.compose")
    assert not allowed(ALLOWED["viewer.gpu"], "viewer.app.state")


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
