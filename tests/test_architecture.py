"""The house holds its shape: imports run downward through the layers of pyproject.toml's import-linter
contracts (type-only and function-level imports included), no modules import each other in a circle,
and docs/architecture.md names exactly the modules that exist."""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, subprocess_env

SRC = ROOT / "src" / "dqnrepro"
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"


def lint_imports(src: Path) -> subprocess.CompletedProcess:
    """import-linter over the package found in ``src`` (its parent on PYTHONPATH wins over the install)."""
    return subprocess.run(
        [str(LINT_IMPORTS), "--config", str(ROOT / "pyproject.toml"), "--no-cache"],
        cwd=ROOT,
        env=subprocess_env(PYTHONPATH=str(src.parent)),
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_imports_run_downward_through_the_layers_and_never_in_a_circle():
    done = lint_imports(SRC)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    contracts = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    assert f"{len(contracts)} kept, 0 broken" in done.stdout  # every contract checked, none skipped


def test_every_module_has_its_place_in_the_layers():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    with open(ROOT / "pyproject.toml", "rb") as f:
        contracts = tomllib.load(f)["tool"]["importlinter"]["contracts"]
    layers = next(c for c in contracts if c["type"] == "layers")["layers"]
    placed = {m.strip() for layer in layers for m in re.split(r"[|:]", layer)}
    modules = {f"dqnrepro.{p.stem}" for p in SRC.glob("*.py") if p.name != "__init__.py"}
    for package in (p for p in SRC.iterdir() if (p / "__init__.py").is_file()):
        inner = {f"dqnrepro.{package.name}.{p.stem}" for p in package.glob("*.py") if p.name != "__init__.py"}
        inner |= {
            f"dqnrepro.{package.name}.{p.name}" for p in package.iterdir() if (p / "__init__.py").is_file()
        }
        if f"dqnrepro.{package.name}" in placed:
            modules.add(f"dqnrepro.{package.name}")
        else:  # placed module by module, its __init__ importing nothing of the project (no layer of its own)
            assert "from dqnrepro" not in (package / "__init__.py").read_text(), package
            modules |= inner
    assert modules == placed, {"not placed": sorted(modules - placed), "gone": sorted(placed - modules)}


def test_every_analysis_module_has_its_place_in_its_layers():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    with open(ROOT / "pyproject.toml", "rb") as f:
        contracts = tomllib.load(f)["tool"]["importlinter"]["contracts"]
    layers = next(c for c in contracts if c["type"] == "layers" and c["name"].startswith("analysis:"))
    placed = {m.strip() for layer in layers["layers"] for m in re.split(r"[|:]", layer)}
    modules = {f"analysis.{p.stem}" for p in (ROOT / "analysis").glob("*.py") if p.name != "__init__.py"}
    assert modules == placed, {"not placed": sorted(modules - placed), "gone": sorted(placed - modules)}


def _script_imports(folder: Path, scripts: set[str]) -> dict[str, set[str]]:
    """Which of ``scripts`` (module names importable by name, a script's own folder first on its path)
    each file of ``folder`` imports, at its top, inside a function or under TYPE_CHECKING alike."""
    found = {}
    for path in sorted(folder.glob("*.py")):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
        found[path.stem] = names & scripts
    return found


def test_the_benchmark_scripts_import_each_other_in_no_circle_and_analysis_imports_none():
    scripts = {p.stem for p in (ROOT / "benchmarks").glob("*.py")}
    assert {"bench", "atari", "measure"} <= scripts
    imports = _script_imports(ROOT / "benchmarks", scripts)
    assert "atari" in imports["bench"]  # an import inside a function counts (bench.atari_row's)

    def circle_from(start: str, path: tuple[str, ...]) -> tuple[str, ...] | None:
        for imported in sorted(imports[path[-1]]):
            if imported == start:
                return (*path, start)
            if imported not in path and (found := circle_from(start, (*path, imported))):
                return found
        return None

    circles = [c for name in sorted(imports) if (c := circle_from(name, (name,)))]
    assert not circles, circles
    analysis = _script_imports(ROOT / "analysis", scripts | {"benchmarks"})
    assert not any(analysis.values()), {m: sorted(n) for m, n in analysis.items() if n}


# An upward import of each kind the contract must see: the file format importing the setup's Job.
UPWARD = {
    "type-only": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from dqnrepro.job import Job\n",
    "inside a function": "def _job():\n    from dqnrepro.job import Job\n    return Job\n",
}


@pytest.mark.parametrize("kind", sorted(UPWARD))
def test_the_contract_refuses_an_upward_import_of_any_kind(tmp_path: Path, kind: str):
    copy = tmp_path / "src" / "dqnrepro"
    shutil.copytree(SRC, copy, ignore=shutil.ignore_patterns("__pycache__"))
    checkpoint = copy / "checkpoint.py"
    checkpoint.write_text(checkpoint.read_text() + "\n\n" + UPWARD[kind])
    done = lint_imports(copy)
    assert done.returncode != 0
    assert "layers: entry > loop" in done.stdout and "BROKEN" in done.stdout
    assert "no import circle in dqnrepro BROKEN" in done.stdout  # job imports checkpoint: a circle too


def _modules() -> set[str]:
    """Every module of src/dqnrepro as architecture.md names it: ``name.py`` (a package's too), a package
    as ``name/``."""
    found = {p.name for p in SRC.rglob("*.py") if p.name != "__init__.py" and "__pycache__" not in p.parts}
    found |= {f"{p.name}/" for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    return found


def test_architecture_md_names_every_module_and_no_module_that_is_gone():
    text = (ROOT / "docs" / "architecture.md").read_text()
    table = text[text.index("## One line per module") :]
    table = table[: table.index("\n## ", 1)]
    named = set(re.findall(r"`([a-z0-9_]+\.py|[a-z0-9_]+/)`", table))
    modules = _modules()
    assert not modules - named, f"modules architecture.md does not describe: {sorted(modules - named)}"
    assert not named - modules, f"architecture.md names modules that do not exist: {sorted(named - modules)}"
