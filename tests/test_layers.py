"""The import layers of pyproject.toml ``[tool.importlinter]`` (docs/DESIGN.md): the code keeps
them, and a copy of the code with one of the old cycles put back (as a function-level import,
where they used to hide) breaks them."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _lint(root: Path) -> subprocess.CompletedProcess:
    """import-linter on the packages under ``root`` with the repository's contracts."""
    code = ("import sys; from importlinter.cli import lint_imports; "
            f"sys.exit(lint_imports(config_filename={str(root / 'pyproject.toml')!r}, no_cache=True, no_logo=True))")
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True,
                          timeout=240)


def test_the_code_keeps_its_import_contracts():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 kept, 0 broken" in r.stdout


def _copy(tmp_path: Path) -> Path:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for pkg in ("fleetctl", "sitl_mock"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=ignore)
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def _append(path: Path, code: str) -> None:
    path.write_text(path.read_text(encoding="utf-8") + "\n\n" + code + "\n", encoding="utf-8")


# (file, function-level import appended, the contract that must break, what its report names)
OLD_CYCLES = {
    "theory imports sim": (
        [("fleetctl/theory/directed.py", "def _campaign():\n    from fleetctl.sim import simulate\n    return simulate")],
        "fleetctl layers", "fleetctl.theory.directed -> fleetctl.sim"),
    "theory imports mission sampling": (
        [("fleetctl/theory/check.py", "def _draw():\n    from fleetctl.mission.sampling import one_draw\n    return one_draw")],
        "fleetctl layers", "fleetctl.theory.check -> fleetctl.mission.sampling"),
    "controller and directed import each other": (
        [("fleetctl/laws/controller.py", "def _directed():\n    from fleetctl.laws import directed\n    return directed"),
         ("fleetctl/laws/directed.py", "def _register():\n    from fleetctl.laws.controller import Controller\n    return Controller")],
        "no import cycles", "fleetctl.laws"),
    "the mock imports fleetctl": (
        [("sitl_mock/__init__.py", "def _peek():\n    import fleetctl.laws\n    return fleetctl.laws")],
        "sitl_mock and fleetctl", "sitl_mock"),
}


@pytest.mark.parametrize("case", sorted(OLD_CYCLES))
def test_an_old_cycle_put_back_breaks_a_contract(case, tmp_path):
    edits, contract, names = OLD_CYCLES[case]
    root = _copy(tmp_path)
    for rel, code in edits:
        _append(root / rel, code)
    r = _lint(root)
    assert r.returncode != 0
    out = r.stdout
    assert "Broken contracts" in out, out + r.stderr
    broken = out[out.index("Broken contracts"):]
    assert contract in broken and names in broken, broken
