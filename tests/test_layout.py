"""The layout's rules (README, Architecture): each package imports only what it may, and every
third-party package it imports is declared in pyproject.toml and pinned in requirements.lock."""

from __future__ import annotations

import ast
import functools
import re
import sys
import tomllib
from importlib.metadata import packages_distributions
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


# --- declared dependencies: pyproject.toml names them, requirements.lock pins them -------------------

PROJECT_PACKAGES = {"protocol", "analyzer", "synthesizer", "lab", "tests"}
# modules that import an optional extra, lazily, for one command
EXTRA_USERS = {"synthesizer/pictures.py": "inspect", "synthesizer/__main__.py": "inspect",
               "lab/bench/web_viewers.py": "test"}  # drives the browser the tests use (playwright)


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(requirement: str) -> str:
    return _norm(re.split(r"[\[<>=!~;\s]", requirement.strip(), maxsplit=1)[0])


def _lock() -> tuple[set[str], set[str]]:
    """(pinned names, names pinned on a '# no-deps:' line) of requirements.lock."""
    pinned, no_deps = set(), set()
    for line in (PROJECT_ROOT / "requirements.lock").read_text().splitlines():
        if line.startswith("# no-deps: "):
            no_deps.add(_requirement_name(line.removeprefix("# no-deps: ")))
        elif line.strip() and not line.startswith("#"):
            assert "==" in line, f"requirements.lock: {line!r} is not pinned"
            pinned.add(_requirement_name(line))
    return pinned, no_deps


def _declared() -> dict[str, set[str]]:
    """'runtime' and each extra -> the distribution names pyproject.toml declares (extras expanded)."""
    project = tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text())["project"]
    groups = {"runtime": set(map(_requirement_name, project["dependencies"]))}
    for extra, reqs in project["optional-dependencies"].items():
        groups[extra] = set()
        for req in reqs:
            if _requirement_name(req) == _norm(project["name"]):
                groups[extra] |= set(re.search(r"\[(.*)\]", req).group(1).split(","))
            else:
                groups[extra].add(_requirement_name(req))
    for names in groups.values():  # "ninebyte[inspect]" inside an extra -> inspect's own names
        for extra in [n for n in names if n in groups and n != "runtime"]:
            names |= groups[extra]
            names.discard(extra)
    return groups


def test_every_declared_dependency_is_pinned_in_the_lock():
    pinned, no_deps = _lock()
    declared = set().union(*_declared().values())
    assert declared - pinned == set()
    assert no_deps == {"mediapipe"} and not no_deps & pinned


def test_mediapipe_version_lives_only_in_the_lock():
    for name in ("Makefile", ".docker/Dockerfile", "pyproject.toml"):
        assert "mediapipe==" not in (PROJECT_ROOT / name).read_text(), name


@functools.cache
def _import_names() -> dict[str, list[str]]:
    return packages_distributions()  # scans every installed distribution: once


def _distributions_of(module: str) -> set[str]:
    return {_norm(d) for d in _import_names().get(module, [])}


@pytest.mark.parametrize("package", ["protocol", "analyzer", "synthesizer", "lab", "tests"])
def test_every_third_party_import_is_declared(package):
    declared = _declared()
    _, no_deps = _lock()
    allowed = declared["runtime"] | no_deps
    if package == "tests":
        allowed |= declared["test"]
    local = {p.stem for p in (PROJECT_ROOT / "tests").rglob("*.py")} | PROJECT_PACKAGES
    undeclared = {}
    for path in sorted((PROJECT_ROOT / package).rglob("*.py")):
        rel = str(path.relative_to(PROJECT_ROOT))
        ok = allowed | declared.get(EXTRA_USERS.get(rel, ""), set())
        for module in imported_top_levels(path) - set(sys.stdlib_module_names) - local:
            dists = _distributions_of(module)
            if not dists or not dists & ok:
                undeclared.setdefault(rel, []).append(f"{module} ({', '.join(sorted(dists)) or 'not installed'})")
    assert not undeclared


def test_what_mediapipe_needs_is_declared_less_its_opencv():
    from importlib.metadata import requires

    needs = {_requirement_name(r) for r in requires("mediapipe") or [] if "extra ==" not in r}
    assert "opencv-contrib-python" in needs  # why it goes in --no-deps
    assert needs - {"opencv-contrib-python"} - _declared()["runtime"] == set()


# The size rule of the README's architecture section: a module is one idea, a function one job.
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 400, 60


def _oversized(path: Path) -> list[str]:
    """What breaks the size rule in one file: the module itself, or any of its functions."""
    text = path.read_text()
    found = [f"{path}: {len(text.splitlines())} lines"] if len(text.splitlines()) > MAX_MODULE_LINES else []
    for node in ast.walk(ast.parse(text, str(path))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            if length > MAX_FUNCTION_LINES:
                found.append(f"{path}:{node.lineno} {node.name}: {length} lines")
    return found


@pytest.mark.parametrize("package", ["analyzer", "synthesizer", "protocol", "lab"])
def test_modules_and_functions_stay_small(package):
    paths = sorted(p for p in (PROJECT_ROOT / package).rglob("*.py") if "node_modules" not in p.parts)
    assert paths
    assert [line for p in paths for line in _oversized(p)] == []


def test_the_size_rule_sees_a_long_function(tmp_path):
    long = tmp_path / "long.py"
    long.write_text("def f():\n" + "    x = 1\n" * MAX_FUNCTION_LINES)
    assert _oversized(long) == [f"{long}:1 f: {MAX_FUNCTION_LINES + 1} lines"]
