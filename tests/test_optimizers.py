"""The optimizer comparison (launcher/optimizers.py): its paired tests and a tiny run."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from launcher.optimizers import sign_test, wilcoxon

pytestmark = pytest.mark.timeout(300)


def test_sign_test_is_the_exact_binomial() -> None:
    assert sign_test([-1.0] * 10) == (10, 0, 2 / 2 ** 10)
    w, lo, p = sign_test([-1.0] * 7 + [1.0] * 3 + [0.0])  # the tie is left out
    assert (w, lo) == (7, 3) and math.isclose(p, 2 * (1 + 10 + 45 + 120) / 1024)
    assert sign_test([])[2] == 1.0


def test_wilcoxon_finds_a_consistent_shift_and_not_noise() -> None:
    assert wilcoxon([-0.1 * (i + 1) for i in range(20)]) < 1e-3
    assert wilcoxon([(-1) ** i * (i + 1) for i in range(20)]) > 0.5


def test_the_experiment_runs_end_to_end(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "experiment", "optimizers",
                        "--runs", "1", "--sizes", "3", "--steps", "60", "--jobs", "2",
                        "--out", str(tmp_path), "--quiet"], capture_output=True, text=True,
                       timeout=240)
    assert p.returncode == 0, p.stderr
    tab = json.loads((tmp_path / "optimizers.json").read_text())["table"]
    assert len(tab) == 3 * 2 * 2  # optimizers x margins x noise levels
    assert all(t["runs"] == 1 for t in tab)
    assert (tmp_path / "optimizers.png").exists() and (tmp_path / "optimizers.md").exists()
