"""ruff (configured in pyproject.toml) is clean over the whole repository: the test command runs the linter
(ruff comes with the test extra; without it this test fails, it does not skip)."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_is_clean():
    result = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "."], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, f"ruff check . found:\n{result.stdout}{result.stderr}"
