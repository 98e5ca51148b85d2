"""Layers only point down: controller imports none of hal/sim_backend/tools; sim_backend not controller."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "controller": {"hal", "sim_backend", "tools"},
    "sim_backend": {"controller", "hal", "tools"},
    "hal": {"controller", "tools"},
}


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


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
        assert not mods & {"time", "socket", "serial", "can", "threading", "os"}, path
