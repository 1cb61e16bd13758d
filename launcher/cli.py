"""`launcher`: the command line of bso-swarm.

    launcher simulate --n N --steps S --seed K --out DIR [--route straight|uturn]
    launcher experiment formation|uturn|scalability|baselines [--out DIR] [--runs R] ...

Every subcommand has the shape main(argv) -> exit code; a bad option or value prints one
line `launcher: error: ...` and exits 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agents.robot import BEHAVIOURS, TUNINGS, RobotConfig, make_config
from agents.route import ROUTE_NAMES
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
                   help="bso: online BSO-OS gains (the paper); fixed: a fixed set; pso, random: "
                   "baseline online tuners")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--record", action="store_true",
                   help="also write a Rerun recording DIR/run.rrd (simulate only, for now)")


def robot_config(args: argparse.Namespace) -> RobotConfig:
    return make_config(args.route, args.behaviour, args.tuning)


def _out_dir(args: argparse.Namespace, command: str) -> Path:
    return args.out or Path("runs") / f"{command}-n{args.n}-s{args.seed}"


def cmd_simulate(args: argparse.Namespace) -> int:
    cfg = RunConfig(n_robots=args.n, steps=args.steps, seed=args.seed, route=args.route,
                    robot=robot_config(args))
    out = _out_dir(args, "simulate")
    bar = Progress(args.steps, "simulate", enabled=False if args.quiet else None)
    summary = run_inprocess(cfg, out, lambda k, e: bar.update(k, f"err {e:.3f} m"),
                            record=args.record)
    bar.close()
    conv = summary["convergence_step"]
    err = summary["mean_error_m"]
    sep = summary["min_separation_m"]
    print(f"mean error {err if err is None else round(err, 4)} m, convergence step {conv}, "
          f"min separation {'-' if sep is None else f'{sep:.3f}'} m, "
          f"valid V {summary['valid_v']}, "
          f"{summary['timing']['steps_per_s']:.0f} steps/s")
    print(f"outputs in {out}/ (summary.json, swarm.csv, robots.csv, poses.csv)")
    return 0


def _positive_float(name: str):  # type: ignore[no-untyped-def]
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (v > 0 and v < 1e6):
            raise argparse.ArgumentTypeError(f"{name} must be > 0, got {text}")
        return v
    return parse


def cmd_spawn(args: argparse.Namespace) -> int:
    from launcher.spawn import SpawnConfig, spawn

    out = _out_dir(args, "spawn")
    return spawn(SpawnConfig(n=args.n, steps=args.steps, seed=args.seed, out=out,
                             route=args.route, behaviour=args.behaviour, tuning=args.tuning,
                             rate_hz=args.rate, quiet=args.quiet, noop=args.noop,
                             zygote=not args.no_zygote))


def _ids(text: str) -> list[int]:
    """'0-10,12' -> [0..10, 12]."""
    out: list[int] = []
    try:
        for part in text.split(","):
            a, _, b = part.partition("-")
            lo, hi = int(a), int(b or a)
            if lo < 0 or hi < lo:
                raise ValueError
            out.extend(range(lo, hi + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--ids must look like 0-10,12, got {text!r}") from None
    return out


def _bus_args(args: argparse.Namespace) -> list[str]:
    if args.zenoh_config is not None:
        return ["--zenoh-config", str(args.zenoh_config)]
    return ["--connect", args.connect]


def cmd_world(args: argparse.Namespace) -> int:
    from world import node

    argv = ["--run", args.run, *_bus_args(args), "--n", str(args.n), "--steps",
            str(args.steps), "--seed", str(args.seed), "--route", args.route, "--behaviour",
            args.behaviour, "--tuning", args.tuning, "--out", str(_out_dir(args, "world")),
            "--ready-timeout", str(args.ready_timeout)]
    if args.rate is not None:
        argv += ["--rate", str(args.rate)]
    return node.main(argv)


def cmd_robots(args: argparse.Namespace) -> int:
    """Start the given robot ids as child processes here and wait for them."""
    import os
    import subprocess

    procs = []
    for i in args.ids:
        argv = [sys.executable, "-m", "agents.node", "--id", str(i), "--run", args.run,
                *_bus_args(args), "--seed", str(args.seed), "--route", args.route,
                "--behaviour", args.behaviour, "--tuning", args.tuning,
                "--parent-pid", str(os.getpid())]
        procs.append(subprocess.Popen(argv, stdin=subprocess.DEVNULL))
    try:
        codes = [p.wait() for p in procs]
    except KeyboardInterrupt:
        for p in procs:
            p.terminate()
        codes = [p.wait() for p in procs]
    bad = [(i, c) for i, c in zip(args.ids, codes, strict=True) if c != 0]
    for i, c in bad:
        print(f"launcher: robot {i} ended with {c}", file=sys.stderr)
    return 1 if bad else 0


def cmd_router(args: argparse.Namespace) -> int:
    """A standalone Zenoh router (no zenohd needed) for runs across machines."""
    import time

    from wire.proc import stop_event
    from wire.zsession import open_session, router_config

    host, _, port = args.listen.removeprefix("tcp/").rpartition(":")
    stop = stop_event()
    s = open_session(router_config(host, int(port)))
    print(f"launcher: router listening on {args.listen}", file=sys.stderr, flush=True)
    while not stop.is_set():
        time.sleep(0.2)
    s.close()
    return 0


def _endpoint(text: str) -> str:
    host, sep, port = text.removeprefix("tcp/").rpartition(":")
    if not text.startswith("tcp/") or not sep or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"endpoint must look like tcp/HOST:PORT, got {text!r}")
    return text


def _add_bus_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", required=True, help="run id shared by the world and its robots")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--connect", type=_endpoint,
                   help="Zenoh router endpoint, e.g. tcp/10.0.0.5:7447")
    g.add_argument("--zenoh-config", type=Path, help="a standard Zenoh JSON5 config file")


# -- launcher experiment (launcher/experiments.py) -------------------------------------------
def _sizes(text: str) -> tuple[int, ...]:
    """'5,11,21' -> (5, 11, 21); each N in [2, MAX_ROBOTS] (a leader and a follower)."""
    try:
        sizes = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--sizes must look like 5,11,21, got {text!r}") from None
    if not sizes or any(not 2 <= n <= MAX_ROBOTS for n in sizes):
        raise argparse.ArgumentTypeError(f"--sizes must be in [2, {MAX_ROBOTS}], got {text!r}")
    return tuple(dict.fromkeys(sizes))


def _add_experiment(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from launcher.experiments import ENGINES, EXPERIMENTS

    ex = sub.add_parser("experiment", help="reproduce a result of the paper or a baseline "
                        "(docs/results.md): runs, CSV, PNG figures, markdown table")
    ex.add_argument("name", choices=EXPERIMENTS)
    ex.add_argument("--out", type=Path, default=None,
                    help="output folder (default runs/experiment-<name>)")
    ex.add_argument("--runs", type=_positive_int("--runs", 1, 1000), default=None,
                    help="seeds 1..R per case (default 10; baselines 5)")
    ex.add_argument("--sizes", type=_sizes, default=None,
                    help="robot counts N, e.g. 5,11 (default: the paper's for the experiment)")
    ex.add_argument("--jobs", type=_positive_int("--jobs", 1, 256), default=None,
                    help="runs at once (default: CPU count in-process, 1 distributed)")
    ex.add_argument("--engine", choices=ENGINES, default="inprocess")
    ex.add_argument("--steps", type=_positive_int("--steps", 1), default=None,
                    help="steps of every run (default: grows with N, see steps_for)")
    ex.add_argument("--quiet", action="store_true", help="no progress bar")
    ex.add_argument("--replot", action="store_true",
                    help="only redraw the figures and results.md of a finished --out DIR")
    ex.set_defaults(func=cmd_experiment)


def cmd_experiment(args: argparse.Namespace) -> int:
    import os

    from launcher.experiments import (
        DEFAULT_RUNS,
        DEFAULT_SIZES,
        ExperimentConfig,
        replot,
        run_experiment,
    )

    if args.name == "baselines" and args.engine == "distributed":
        sys.stderr.write("launcher: error: baselines runs in-process only (fixed gain sets "
                         "are not passed to robot processes)\n")
        return 2
    jobs = args.jobs or ((os.cpu_count() or 1) if args.engine == "inprocess" else 1)
    runs = args.runs or DEFAULT_RUNS[args.name]
    sizes = args.sizes or DEFAULT_SIZES[args.name]
    out = args.out or Path("runs") / f"experiment-{args.name}"
    if args.replot:
        if not (out / "experiment.json").exists():
            sys.stderr.write(f"launcher: error: --replot: no finished experiment in {out}\n")
            return 2
        return replot(ExperimentConfig(args.name, out, runs, sizes, jobs))
    cmd = (f"launcher experiment {args.name} --runs {runs} --sizes {','.join(map(str, sizes))} "
           f"--jobs {jobs} --engine {args.engine}"
           + (f" --steps {args.steps}" if args.steps else "") + f" --out {out}")
    return run_experiment(ExperimentConfig(
        name=args.name, out=out, runs=runs, sizes=sizes, jobs=jobs, engine=args.engine,
        steps=args.steps, quiet=args.quiet, command=cmd))


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="launcher", description="bso-swarm: BSO-tuned V formation "
                           "of unicycle robots, in one process or one process per robot")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    sim = sub.add_parser("simulate", help="world and all robots in one process (deterministic)")
    _add_run_options(sim, default_n=11, default_steps=1000)
    sim.set_defaults(func=cmd_simulate)
    sp = sub.add_parser("spawn", help="one OS process per robot over Zenoh (embedded router)")
    _add_run_options(sp, default_n=21, default_steps=600)
    sp.add_argument("--rate", type=_positive_float("--rate"), default=None,
                    help="real-time mode: ticks per second on the wall clock (default: "
                    "lockstep)")
    sp.add_argument("--noop", action="store_true",
                    help="benchmark ceiling: robots answer with a canned outbox, no work")
    sp.add_argument("--no-zygote", action="store_true",
                    help="start each robot with its own interpreter instead of forking it "
                    "from the preloaded fork server (slower start, more memory)")
    sp.set_defaults(func=cmd_spawn)
    wo = sub.add_parser("world", help="the world process alone, connected to a router")
    _add_run_options(wo, default_n=21, default_steps=600)
    _add_bus_options(wo)
    wo.add_argument("--rate", type=_positive_float("--rate"), default=None)
    wo.add_argument("--ready-timeout", type=_positive_float("--ready-timeout"), default=60.0)
    wo.set_defaults(func=cmd_world)
    ro = sub.add_parser("robots", help="a group of robot processes, connected to a router")
    ro.add_argument("--ids", type=_ids, required=True, help="robot ids, e.g. 0-10,12")
    ro.add_argument("--seed", type=_positive_int("--seed", 0), default=1)
    ro.add_argument("--route", choices=ROUTE_NAMES, default="straight")
    ro.add_argument("--behaviour", choices=BEHAVIOURS, default="formation")
    ro.add_argument("--tuning", choices=TUNINGS, default="bso")
    _add_bus_options(ro)
    ro.set_defaults(func=cmd_robots)
    rt = sub.add_parser("router", help="a standalone Zenoh router (instead of zenohd)")
    rt.add_argument("--listen", type=_endpoint, required=True, help="tcp/HOST:PORT")
    rt.set_defaults(func=cmd_router)
    _add_experiment(sub)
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
