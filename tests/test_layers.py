"""Layers only point down, and each room holds one kind of thing.

controller imports none of hal/sim_backend/tools and does no I/O; sim_backend imports no controller,
hal or tools; hal no controller or tools; the real-time runner reaches no simulator; command
modules (tools/cli) import no other command module.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "controller": {"hal", "sim_backend", "tools"},
    "sim_backend": {"controller", "hal", "tools"},
    "hal": {"controller", "tools"},
}


def imported_modules(path: Path) -> set[str]:
    """Every module ``path`` imports, by full dotted name (``from a.b import c`` gives a.b and a.b.c)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def imports(path: Path) -> set[str]:
    return {m.split(".")[0] for m in imported_modules(path)}


def module_path(name: str) -> Path | None:
    p = ROOT / Path(*name.split("."))
    for cand in (p.with_suffix(".py"), p / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def reach(start: str) -> set[str]:
    """The project modules ``start`` imports, directly or through other project modules."""
    seen: set[str] = set()
    todo = [start]
    while todo:
        name = todo.pop()
        path = module_path(name)
        if path is None or name in seen:
            continue
        seen.add(name)
        todo += [m for m in imported_modules(path) if m.split(".")[0] in FORBIDDEN or m.startswith("tools")]
    return seen


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_layering(package):
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        hit = imports(path) & FORBIDDEN[package]
        if hit:
            bad.append(f"{path.relative_to(ROOT)} imports {sorted(hit)}")
    assert not bad, "; ".join(bad)


def test_controller_has_no_clock_or_io():
    for path in sorted((ROOT / "controller").rglob("*.py")):
        mods = imports(path)
        assert not mods & {"time", "socket", "serial", "can", "threading", "os", "io", "pathlib"}, path
        tree = ast.parse(path.read_text(encoding="utf-8"))
        calls = {
            n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
        }
        assert "open" not in calls, f"{path} opens a file"


@pytest.mark.parametrize("runner", ["tools.runners.realtime", "tools.runners.cycle"])
def test_real_time_runner_reaches_no_simulator(runner):
    hit = sorted(m for m in reach(runner) if m.startswith(("sim_backend", "hal.sim", "hal.emulated")))
    assert not hit, f"{runner} reaches {hit}"


def test_command_modules_import_no_other_command_module():
    bad = []
    for path in sorted((ROOT / "tools" / "cli").glob("*.py")):
        if path.name in ("__init__.py", "__main__.py"):  # the package's entry, not a command
            continue
        hit = sorted(m for m in imported_modules(path) if m.startswith("tools.cli") and module_path(m))
        if hit:
            bad.append(f"{path.relative_to(ROOT)} imports {hit}")
    assert not bad, "; ".join(bad)


def test_no_library_function_is_named_like_a_test():
    bad = []
    for package in ("controller", "hal", "sim_backend", "tools"):
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            bad += [
                f"{path.relative_to(ROOT)}:{n.name}"
                for n in tree.body
                if isinstance(n, ast.FunctionDef | ast.ClassDef) and n.name.lower().startswith("test")
            ]
    assert not bad, f"pytest would collect these: {bad}"
