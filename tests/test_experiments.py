"""`launcher experiment`: a reduced scalability sweep end to end (runs in CI), the plan of
every experiment, and bad input."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from launcher.experiments import (
    BASELINE_VARIANTS,
    BEST_FIXED_GAINS,
    CONTROLLERS,
    PAPER_SIZES,
    ExperimentConfig,
    aggregate,
    change_step,
    load_rows,
    markdown_table,
    merge_rows,
    plan,
    replot,
    run_spec,
    scenario_plan,
    scenario_toml,
    steps_for,
    write_tables,
)
from model.spec import spec_for


def test_reduced_scalability_sweep(tmp_path: Path) -> None:
    out = tmp_path / "sc"
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "experiment", "scalability",
                        "--sizes", "5,11", "--runs", "2", "--jobs", "2", "--steps", "800",
                        "--out", str(out)], capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr
    with open(out / "runs.csv") as f:
        runs = list(csv.DictReader(f))
    assert sorted((int(r["n"]), int(r["seed"])) for r in runs) == [(5, 1), (5, 2), (11, 1),
                                                                 (11, 2)]
    for r in runs:
        err = float(r["mean_error_m"])
        assert math.isfinite(err) and 0.0 < err < 0.05, r  # the paper's level, not a zero
        assert r["convergence_step"] != "" and 0 < int(r["convergence_step"]) < 800, r
        assert r["valid_v"] == "True" and float(r["min_separation_m"]) >= 0.5, r
    with open(out / "table.csv") as f:
        table = {int(t["n"]): t for t in csv.DictReader(f)}
    assert set(table) == {5, 11}
    for t in table.values():
        assert t["converged"] == "2" and t["runs"] == "2"
        assert 0.0 < float(t["error_m"]) < 0.05 and 0.0 < float(t["conv_s"]) < 80.0
    md = (out / "results.md").read_text()
    assert "| straight | 11 | inprocess | 800 | 2/2 |" in md
    for png in ("scalability.png", "scalability_errors_n11.png", "scalability_series.png"):
        assert f"]({png})" in md
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and 10_000 < len(data) < 300_000
    with open(out / "series.csv") as f:
        series = list(csv.DictReader(f))
    assert len(series) == 4 * 80  # every 10 steps
    kept = out / "runs" / "inprocess-straight-bso-n11-s1"
    assert json.loads((kept / "summary.json").read_text())["n_robots"] == 11
    assert json.loads((out / "experiment.json").read_text())["wall_s"] > 0


def test_plans() -> None:
    def cfg(name: str, sizes: tuple[int, ...], runs: int = 10) -> ExperimentConfig:
        return ExperimentConfig(name, Path("x"), runs, sizes, 1)

    sc = plan(cfg("scalability", PAPER_SIZES))
    assert len(sc) == 120 and [s for s in sc if s.keep] == [s for s in sc
                                                           if s.n == 51 and s.seed == 1]
    assert [steps_for(n, "straight") for n in (5, 21, 31, 41, 51)] == [1000, 1500, 2000, 3000,
                                                                        4000]
    fo = plan(cfg("formation", (11,)))
    assert {s.route for s in fo} == {"straight"} and sum(s.keep for s in fo) == 1
    assert {s.route for s in plan(cfg("uturn", (11,)))} == {"uturn"}
    bl = plan(cfg("baselines", (11,), runs=2))
    assert {(s.control, s.controller) for s in bl} == set(BASELINE_VARIANTS.values())
    assert len(bl) == 5 * len(BASELINE_VARIANTS) * 2  # scenarios x controllers x seeds
    assert {s.route for s in bl} == {"straight", "uturn"}
    changed = [s for s in bl if s.faults]
    assert {s.faults for s in changed} == {"removed", "added", "noise"}
    assert all(s.steps == change_step(11) + 800 for s in changed)
    assert {s.controller for s in bl if s.control == "robust"} == {"bso", "fixed"}


def test_baselines_control_column_keeps_the_paper_rows() -> None:
    """The paper's rows of the baselines plan are the runs they were before the control
    column (same tags, same specs: the table's old rows stay valid); the robust rows differ
    only in the control mode; --controllers keeps only the rows it names."""
    cfg = ExperimentConfig("baselines", Path("x"), 1, (11,), 1)
    runs = plan(cfg)
    paper = [r for r in runs if r.control == "paper"]
    assert [r.controller for r in paper[:5]] == list(CONTROLLERS)[:5]
    r = next(r for r in paper if r.faults == "noise" and r.controller == "best-fixed")
    assert r.tag == "straight-noise-best-fixed-n11-s1"
    assert run_spec(r) == spec_for(11, r.steps, 1, "straight", tuning="fixed",
                                   fixed_gains=BEST_FIXED_GAINS,
                                   faults=scenario_plan("noise", 11))
    rb = next(x for x in runs if x.control == "robust" and x.controller == "bso"
              and x.scenario == r.scenario)
    assert rb.tag == "straight-noise-robust-bso-n11-s1"
    assert run_spec(rb).control.mode == "robust" and run_spec(rb).control.tuning == "bso"
    fx = run_spec(replace(rb, controller="fixed"))
    assert fx.control.tuning == "fixed" and fx.control.fixed_gains is None  # the default set
    only = plan(replace(cfg, controllers=("robust bso", "robust fixed")))
    assert len(only) == 5 * 2 and {x.control for x in only} == {"robust"}
    with pytest.raises(ValueError, match="unknown baselines controller 'x'"):
        plan(replace(cfg, controllers=("x",)))


def _bl_row(scenario: str, seed: int, control: str, ctrl: str, err: float) -> dict:  # type: ignore[type-arg]
    return {"experiment": "baselines", "scenario": scenario, "n": 5, "steps": 100,
            "seed": seed, "route": "straight", "controller": ctrl, "engine": "inprocess",
            "faults": "", "control": control, "mean_error_m": err, "convergence_step": 50,
            "convergence_s": 5.0, "valid_v": True, "min_separation_m": 0.6,
            "final_untracked": 0, "first_formed_step": 40, "peak_after_formed_m": 0.09,
            "mean_after_formed_m": err, "recovery_s": None, "wall_s": 1.0, "cpu_s": 1.0,
            "run_dir": "", "series": [0.5, err]}


def test_baselines_merge_table_and_old_files(tmp_path: Path) -> None:
    """merge_rows replaces a run made again and appends new ones; the table has a control
    column with the robust rows after the paper's; an experiment written before the control
    column (no such column in runs.csv and series.csv) still loads and replots as paper."""
    old = [_bl_row("straight", s, "paper", "bso", 0.01 * s) for s in (1, 2)]
    new = [_bl_row("straight", 2, "paper", "bso", 0.5), _bl_row("straight", 1, "robust",
                                                                  "bso", 0.03)]
    rows = merge_rows(old, new)
    assert [(r["control"], r["seed"], r["mean_error_m"]) for r in rows] == [
        ("paper", 1, 0.01), ("paper", 2, 0.5), ("robust", 1, 0.03)]
    table = aggregate(rows)
    assert [(t["control"], t["runs"]) for t in table] == [("paper", 2), ("robust", 1)]
    md = markdown_table(table, with_controller=True)
    assert md.splitlines()[0].startswith("| scenario | N | control | controller | engine |")
    assert "| straight | 5 | paper | BSO-OS online (paper) | inprocess |" in md
    assert "| straight | 5 | robust | BSO-OS online | inprocess |" in md
    out = tmp_path / "old"
    out.mkdir()
    write_tables(out, old, aggregate(old))
    for name in ("runs.csv", "series.csv"):  # as written before the control column
        with open(out / name) as f:
            lines = list(csv.DictReader(f))
        cols = [c for c in lines[0] if c != "control"]
        with open(out / name, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            w.writerows(lines)
    back = load_rows(out)
    assert [r["control"] for r in back] == ["paper", "paper"]
    assert back[1]["series"] == [0.5, 0.02]
    (out / "experiment.json").write_text(json.dumps(
        {"name": "baselines", "command": "old", "runs": 2, "sizes": [5], "jobs": 1,
         "engine": "inprocess", "wall_s": 1.0, "cpu_s": 2.0, "load_start": 0.0,
         "load_end": 0.0}))
    assert replot(ExperimentConfig("baselines", out, 2, (5,), 1)) == 0
    assert "| straight | 5 | paper | BSO-OS online (paper) |" in (out / "results.md").read_text()
    assert (out / "baselines.png").stat().st_size > 1000


def test_the_swarm_changing_scenarios(tmp_path: Path) -> None:
    from world.faults import Arrive, Crash, load_scenario

    (gone,) = scenario_plan("removed", 11).faults
    assert isinstance(gone, Crash) and gone.ids == (1, 2, 3) and gone.remove
    assert gone.step == change_step(11) == 700
    (late,) = scenario_plan("added", 11).faults
    assert isinstance(late, Arrive) and late.ids == (8, 9, 10) and late.step == 700
    assert "remove = true" in scenario_toml("removed", 11)
    for name in ("removed", "added", "noise"):  # the distributed engine gets the same plan
        f = tmp_path / f"{name}.toml"
        f.write_text(scenario_toml(name, 11))
        assert load_scenario(f) == scenario_plan(name, 11)
    with pytest.raises(ValueError, match="unknown scenario change"):
        scenario_plan("grown", 11)


@pytest.mark.parametrize("args,needle", [
    (["nosuch"], "invalid choice: 'nosuch'"),
    (["scalability", "--sizes", "5,x"], "--sizes must look like 5,11,21"),
    (["scalability", "--sizes", "1"], "--sizes must be in [2, 1000]"),
    (["scalability", "--runs", "0"], "--runs must be in [1, 1000]"),
    (["scalability", "--engine", "cloud"], "invalid choice: 'cloud'"),
    (["faults", "--sizes", "5"], "experiment faults runs its own scenarios"),
    (["formation", "--jobs", "-2"], "--jobs must be in [1, 256]"),
    (["baselines", "--controllers", "bso,sturdy"], "unknown baselines controller 'sturdy'"),
    (["formation", "--merge"], "experiment formation takes no --controllers or --merge"),
])
def test_bad_input_one_line_exit_2(args: list[str], needle: str) -> None:
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "experiment", *args],
                       capture_output=True, text=True)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr


def test_transients_and_aggregate() -> None:
    from launcher.experiments import _transients

    nan = math.nan
    t = _transients([nan, 0.5, 0.08, 0.3, nan, 0.02, 0.01])
    assert t == {"first_formed_step": 2, "peak_after_formed_m": 0.3,
                 "mean_after_formed_m": pytest.approx((0.08 + 0.3 + 0.02 + 0.01) / 4)}
    assert _transients([nan, 0.5])["first_formed_step"] is None

    def row(seed: int, err: float | None, conv: int | None, valid: bool = True) -> dict:  # type: ignore[type-arg]
        return {"scenario": "s", "n": 5, "controller": "bso", "engine": "inprocess",
                "steps": 100, "seed": seed, "mean_error_m": err, "convergence_step": conv,
                "convergence_s": None if conv is None else conv / 10, "valid_v": valid,
                "peak_after_formed_m": None, "min_separation_m": 0.6 + seed / 10,
                "wall_s": 1.0, "cpu_s": 2.0}

    (a,) = aggregate([row(1, 0.01, 50), row(2, 0.03, 70), row(3, 0.5, None),
                      row(4, 0.02, 60, valid=False)])
    assert a["runs"] == 4 and a["converged"] == 2  # no convergence / no valid V: not counted
    assert a["error_m"] == pytest.approx(0.02) and a["conv_s"] == pytest.approx(6.0)
    assert a["final_error_all_m"] == pytest.approx(0.025) and a["min_separation_m"] == 0.7


def test_distributed_engine_rows_equal_inprocess(tmp_path: Path) -> None:
    """The same experiment through `launcher spawn` subprocesses gives the same rows."""
    rows = {}
    for engine in ("inprocess", "distributed"):
        out = tmp_path / engine
        p = subprocess.run([sys.executable, "-m", "launcher.cli", "experiment", "scalability",
                            "--sizes", "5", "--runs", "1", "--steps", "400", "--engine",
                            engine, "--out", str(out), "--quiet"],
                           capture_output=True, text=True, timeout=240)
        assert p.returncode == 0, p.stderr
        with open(out / "runs.csv") as f:
            (rows[engine],) = list(csv.DictReader(f))
    a, b = rows["inprocess"], rows["distributed"]
    assert b["engine"] == "distributed" and a["engine"] == "inprocess"
    for k in ("mean_error_m", "convergence_step", "valid_v", "min_separation_m",
              "peak_after_formed_m"):
        assert a[k] == b[k], k
    assert (tmp_path / "distributed" / "runs" / "distributed-straight-bso-n5-s1" /
            "summary.json").exists()
