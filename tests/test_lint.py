"""The code base passes ruff (configured in pyproject.toml)."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff not installed")
def test_ruff_clean() -> None:
    p = subprocess.run(["ruff", "check", "--output-format", "concise", str(ROOT)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stdout
