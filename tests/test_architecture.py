"""The layers are enforced: the import contracts in pyproject.toml hold, and would catch a break.

``lint-imports`` reads the contracts from pyproject.toml (tabletennis in layers; reps never imports
the simulator, MuJoCo, dm_control or Rerun; only the io layer imports Rerun). The second test runs
the same tool on a two-layer toy package with a wrong-way import, so the first test cannot pass
for want of a working checker.
"""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = shutil.which("lint-imports", path=str(Path(sys.executable).parent))

pytestmark = pytest.mark.skipif(LINT_IMPORTS is None, reason="import-linter is not installed")


def _lint(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [LINT_IMPORTS, "--no-cache", *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def test_the_project_keeps_its_import_contracts():
    result = _lint(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


def test_a_wrong_way_import_breaks_the_layers_contract(tmp_path):
    package = tmp_path / "toy"
    (package / "low").mkdir(parents=True)
    (package / "high").mkdir()
    (package / "__init__.py").write_text("")
    (package / "high" / "__init__.py").write_text("from toy import low\n")
    (package / "low" / "__init__.py").write_text("from toy import high  # the wrong way\n")
    config = tmp_path / "contracts.toml"
    config.write_text(
        '[tool.importlinter]\nroot_packages = ["toy"]\n\n'
        '[[tool.importlinter.contracts]]\nname = "toy layers"\ntype = "layers"\n'
        'layers = ["toy.high", "toy.low"]\n'
    )
    result = _lint(tmp_path, "--config", str(config))
    assert result.returncode != 0
    assert "toy.low -> toy.high" in result.stdout


def test_no_import_circle_and_the_docs_draw_the_code_graph():
    """No circle between modules, none upward, and docs/architecture.md's picture is current."""
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "architecture_graph.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    doc = (ROOT / "docs" / "architecture.md").read_text()
    assert "**0 import circles**" in doc and "**0 imports from a lower layer" in doc
