"""The layout's import rules (README, Architecture): each package imports only what it may."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from protocol.asset_dir import PROJECT_ROOT

# package -> top-level project packages it must never import
FORBIDDEN = {
    "protocol": {"analyzer", "synthesizer", "lab"},
    "analyzer": {"synthesizer", "lab"},
    "synthesizer": {"analyzer", "lab"},
}
# protocol does no network I/O and starts no processes
PROTOCOL_NO = {"socket", "asyncio", "subprocess", "urllib", "http", "multiprocessing"}


def imported_top_levels(path: Path) -> set[str]:
    """Top-level names of every absolute import in a file (relative imports stay in the package)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_only_what_it_may(package):
    offenders = {
        str(p.relative_to(PROJECT_ROOT)): sorted(imported_top_levels(p) & FORBIDDEN[package])
        for p in sorted((PROJECT_ROOT / package).rglob("*.py"))
    }
    assert not {k: v for k, v in offenders.items() if v}


def test_protocol_does_no_network_io():
    offenders = {
        str(p.relative_to(PROJECT_ROOT)): sorted(imported_top_levels(p) & PROTOCOL_NO)
        for p in sorted((PROJECT_ROOT / "protocol").rglob("*.py"))
    }
    assert not {k: v for k, v in offenders.items() if v}


def test_the_checker_sees_imports(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("import synthesizer.face_model\ndef f():\n    from lab.assets import fetch\nfrom . import x\n")
    assert imported_top_levels(probe) == {"synthesizer", "lab"}
