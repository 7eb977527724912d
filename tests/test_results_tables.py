"""The results tables in the docs are the ones the results files give, and a stale one fails.

``scripts/make_results.py --check`` renders every table from its results JSON under
``docs/figures/`` and compares it with the docs; the second test edits one number in a copy of
the repository's docs and shows that the check then fails.
"""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "make_results.py"


def _check(root: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), "--check", "--root", str(root)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_every_results_table_is_the_one_its_results_file_gives():
    result = _check(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr


def test_a_deliberately_edited_number_fails_the_check(tmp_path):
    shutil.copytree(ROOT / "docs" / "figures", tmp_path / "docs" / "figures")
    readme = (ROOT / "README.md").read_text()
    start = readme.index("<!-- results:learners-rally:start -->")
    row = readme.index("| model-based REPS", start)
    cell = readme.index("0.", row)
    edited = readme[:cell] + ("1" if readme[cell] != "1" else "2") + readme[cell + 1 :]
    (tmp_path / "README.md").write_text(edited)
    result = _check(tmp_path)
    assert result.returncode == 1 and "stale" in result.stdout, result.stdout + result.stderr
