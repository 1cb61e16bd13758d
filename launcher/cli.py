"""`launcher`: the command line of bso-swarm.

    launcher simulate --n N --steps S --seed K --out DIR [--route straight|uturn]

Every subcommand has the shape main(argv) -> exit code; a bad option or value prints one
line `launcher: error: ...` and exits 2.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from agents.robot import BEHAVIOURS, TUNINGS, RobotConfig
from agents.route import ROUTE_NAMES, named_route
from launcher.engine import RunConfig, run_inprocess
from launcher.progress import Progress

MAX_ROBOTS = 1000


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _positive_int(name: str, lo: int = 1, hi: int | None = None):  # type: ignore[no-untyped-def]
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"{name} must be {rng}, got {v}")
        return v
    return parse


def _add_run_options(p: argparse.ArgumentParser, default_n: int, default_steps: int) -> None:
    p.add_argument("--n", type=_positive_int("--n", 1, MAX_ROBOTS), default=default_n,
                   help=f"number of robots, leader included (default {default_n})")
    p.add_argument("--steps", type=_positive_int("--steps", 1), default=default_steps,
                   help=f"control steps of 0.1 s (default {default_steps})")
    p.add_argument("--seed", type=_positive_int("--seed", 0), default=1,
                   help="seed of every random choice in the run (default 1)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default runs/<command>-n<N>-s<seed>)")
    p.add_argument("--route", choices=ROUTE_NAMES, default="straight",
                   help="leader route (default straight: 20 m along +y)")
    p.add_argument("--behaviour", choices=BEHAVIOURS, default="formation")
    p.add_argument("--tuning", choices=TUNINGS, default="bso",
                   help="bso: online BSO-OS gains (the paper); fixed: the best fixed set")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def robot_config(args: argparse.Namespace) -> RobotConfig:
    return replace(RobotConfig(), route=named_route(args.route), behaviour=args.behaviour,
                   tuning=args.tuning)


def _out_dir(args: argparse.Namespace, command: str) -> Path:
    return args.out or Path("runs") / f"{command}-n{args.n}-s{args.seed}"


def cmd_simulate(args: argparse.Namespace) -> int:
    cfg = RunConfig(n_robots=args.n, steps=args.steps, seed=args.seed, route=args.route,
                    robot=robot_config(args))
    out = _out_dir(args, "simulate")
    bar = Progress(args.steps, "simulate", enabled=False if args.quiet else None)
    summary = run_inprocess(cfg, out, lambda k, e: bar.update(k, f"err {e:.3f} m"))
    bar.close()
    conv = summary["convergence_step"]
    err = summary["mean_error_m"]
    print(f"mean error {err if err is None else round(err, 4)} m, convergence step {conv}, "
          f"min separation {summary['min_separation_m']:.3f} m, valid V {summary['valid_v']}, "
          f"{summary['timing']['steps_per_s']:.0f} steps/s")
    print(f"outputs in {out}/ (summary.json, swarm.csv, robots.csv)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="launcher", description="bso-swarm: BSO-tuned V formation "
                           "of unicycle robots, in one process or one process per robot")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    sim = sub.add_parser("simulate", help="world and all robots in one process (deterministic)")
    _add_run_options(sim, default_n=11, default_steps=1000)
    sim.set_defaults(func=cmd_simulate)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        sys.stderr.write("launcher: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
