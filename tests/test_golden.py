"""Results do not move: the golden runs (tests/golden_runs.py), saved before the run-spec
and tick-loop refactor, re-run through the command line in both engines, give the same
summaries key by key apart from timing. A key the refactor added is allowed; a key that
went missing or changed value fails."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from golden_runs import CASES, GOLDEN, normalise, run_case

pytestmark = pytest.mark.timeout(600)


@pytest.mark.parametrize("name", sorted(CASES))
def test_golden_summary_unchanged(name: str, tmp_path: Path) -> None:
    want = json.loads((GOLDEN / f"{name}.json").read_text())
    got = normalise(run_case(name, tmp_path / name))
    got = json.loads(json.dumps(got, sort_keys=True))  # the same float round trip as saved
    changed = sorted(k for k in want if got.get(k) != want[k])
    assert not changed, f"{name}: changed {changed}: " + "; ".join(
        f"{k}: {want[k]!r:.200} -> {got.get(k)!r:.200}" for k in changed)
