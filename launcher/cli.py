"""`launcher`: the command line of bso-swarm.

    launcher simulate --n N --steps S --seed K --out DIR [--route straight|uturn]
    launcher spawn ... [--kill-leader-at STEP] [--kill ID@STEP] [--drop P] [--latency D]
                       [--scenario FILE]          (faults: docs/faults.md)
    launcher record --run ID --connect tcp/HOST:PORT --n N --out DIR
    launcher view DIR
    launcher experiment formation|uturn|scalability|baselines [--out DIR] [--runs R] ...

Every subcommand has the shape main(argv) -> exit code; a bad option or value prints one
line `launcher: error: ...` and exits 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from launcher.engine import run_inprocess
from launcher.progress import Progress
from model.faultplan import FaultError, FaultPlan, body_plan_from_options, plan_from_options
from model.routes import ROUTE_NAMES
from model.spec import (
    ABLATIONS,
    BEHAVIOURS,
    CONTROLS,
    INBOXES_DEFAULT,
    MAX_ROBOTS,
    ROBUST_ERROR_FILTER,
    TARGET_FILTERS,
    TUNINGS,
    ClockSpec,
    ControlSpec,
    ProcessSpec,
    RecordSpec,
    RunSpec,
    SpecError,
    default_filter,
)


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


def _inbox_ids(text: str) -> tuple[int, ...] | str:
    return "all" if text == "all" else tuple(_ids(text))


RUN_DEFAULTS = {"simulate": (11, 1000), "spawn": (21, 600), "world": (21, 600),
                "record": (21, 600)}


def _add_run_options(p: argparse.ArgumentParser, default_n: int, default_steps: int) -> None:
    """The options that make a run spec; each defaults to None so that `--spec FILE` can
    tell which were given (the defaults are applied in spec_from_args)."""
    p.add_argument("--spec", type=Path, default=None, metavar="FILE",
                   help="run a saved spec.json (every run writes one); replaces the run "
                   "options below")
    p.add_argument("--n", type=_positive_int("--n", 1, MAX_ROBOTS), default=None,
                   help=f"number of robots, leader included (default {default_n})")
    p.add_argument("--steps", type=_positive_int("--steps", 1), default=None,
                   help=f"control steps of 0.1 s (default {default_steps})")
    p.add_argument("--seed", type=_positive_int("--seed", 0), default=None,
                   help="seed of every random choice in the run (default 1)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default runs/<command>-n<N>-s<seed>)")
    p.add_argument("--route", choices=ROUTE_NAMES, default=None,
                   help="leader route (default straight: 20 m along +y)")
    p.add_argument("--behaviour", choices=BEHAVIOURS, default=None,
                   help="formation (default: the paper's V) or flocking")
    p.add_argument("--tuning", choices=TUNINGS, default=None,
                   help="bso: online BSO-OS gains (the paper, default); fixed: a fixed set; "
                   "pso, random: baseline online tuners")
    p.add_argument("--fixed-gains", type=_gains, default=None, metavar="G1,...,G9",
                   help="with --tuning fixed: the 9 gains kp,ki,kd of x, y, theta (default: "
                   "the best set found offline, docs/comparison.md)")
    p.add_argument("--error-filter", type=_unit_float("--error-filter"), default=None,
                   metavar="A", help="weight of a new slot-error measurement against its "
                   "prediction (default 1: no filter, as in the paper; 0.3 for noisy sensors, "
                   "docs/method.md)")
    p.add_argument("--switch-margin", type=_margin, default=None, metavar="M",
                   help="online tuners adopt the optimizer's best gains when they are this "
                   "much better than the gains in use (default 0.1; 0: every update, as in the "
                   "paper's Algorithm 3)")
    p.add_argument("--target-filter", choices=TARGET_FILTERS, default=None,
                   help="how a follower smooths its target's noisy detections: ema, the "
                   "slot-error filter of weight --error-filter (the default of --control "
                   "paper); kalman, a Kalman filter of the target as a unicycle of unknown "
                   "speed (the default of --control robust; docs/robust.md)")
    p.add_argument("--control", choices=CONTROLS, default=None,
                   help="paper: the published method exactly (default); robust: noise-aware "
                   "tuning in a band round a validated gain set, the slot-error filter on "
                   f"(--error-filter default {ROBUST_ERROR_FILTER}), a range-noise margin in "
                   "anti-collision (docs/robust.md)")
    p.add_argument("--ablate", type=_ablations, default=None, metavar="G,..|paper",
                   help="receivers leave these broadcast groups beyond the paper's unused: "
                   "prog (the leader's route progress), offsets (relayed offsets to the "
                   "leader), claims (formed, target, tdist); paper: all three (docs/method.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _ablations(text: str) -> tuple[str, ...]:
    names = ABLATIONS if text == "paper" else tuple(x for x in text.split(",") if x)
    bad = [x for x in names if x not in ABLATIONS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"--ablate takes {','.join(ABLATIONS)} or paper, got "
                                         f"{text!r}")
    return tuple(dict.fromkeys(names))


def _add_controller_options(p: argparse.ArgumentParser) -> None:
    """Bring your own controller (agents/api.py, docs/controllers.md)."""
    p.add_argument("--controller", default=None, metavar="MODULE:CLASS",
                   help="run a controller of your own in every robot: module:Class or "
                   "path/to/file.py:Class (docs/controllers.md); default the paper's")
    p.add_argument("--controller-params", type=_json_object, default=None, metavar="JSON",
                   help="a JSON object handed to the controller's reset (Setup.params)")


def _json_object(text: str) -> dict[str, object]:
    import json

    try:
        v = json.loads(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--controller-params is not JSON: {exc}") from None
    if not isinstance(v, dict):
        raise argparse.ArgumentTypeError(f"--controller-params must be a JSON object, got "
                                         f"{text!r}")
    return v


def _with_controller(args: argparse.Namespace, spec: RunSpec) -> RunSpec:
    """The spec with --controller and --controller-params, checked once (it loads, it is a
    Controller); one line and exit 2 otherwise."""
    from dataclasses import replace

    from agents.config import resolve_controller

    name, params = getattr(args, "controller", None), getattr(args, "controller_params", None)
    if args.spec is None and name is None and params is not None:
        _fail("--controller-params needs --controller")
    try:
        if args.spec is None and name is not None:
            spec = replace(spec, control=replace(spec.control, controller=name,
                                                 controller_params=params)).check()
        return resolve_controller(spec, set_behaviour=args.spec is None
                                  and args.behaviour is None)
    except SpecError as exc:
        _fail(str(exc))
    raise AssertionError("unreachable")


def _margin(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--switch-margin must be a number, got {text!r}") \
            from None
    if not (math.isfinite(v) and 0 <= v < 1):
        raise argparse.ArgumentTypeError(f"--switch-margin must be in [0, 1), got {text}")
    return v


def _gains(text: str) -> tuple[float, ...]:
    try:
        g = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--fixed-gains must be 9 numbers, got {text!r}") \
            from None
    if len(g) != 9 or not all(math.isfinite(x) and x >= 0 for x in g):
        raise argparse.ArgumentTypeError(f"--fixed-gains must be 9 finite numbers >= 0, got "
                                         f"{text!r}")
    return g


# options that describe the run (dest, flag): refused beside --spec
SPEC_OPTIONS = (("n", "--n"), ("steps", "--steps"), ("seed", "--seed"), ("route", "--route"),
                ("behaviour", "--behaviour"), ("tuning", "--tuning"),
                ("fixed_gains", "--fixed-gains"), ("error_filter", "--error-filter"),
                ("switch_margin", "--switch-margin"), ("control", "--control"),
                ("ablate", "--ablate"), ("target_filter", "--target-filter"),
                ("kill_leader_at", "--kill-leader-at"), ("kill", "--kill"), ("drop", "--drop"),
                ("latency", "--latency"), ("jitter", "--jitter"), ("scenario", "--scenario"),
                ("no_record", "--no-record"), ("record_inboxes", "--record-inboxes"),
                ("rate", "--rate"), ("noop", "--noop"), ("no_zygote", "--no-zygote"),
                ("controller", "--controller"), ("controller_params", "--controller-params"),
                ("bias", "--bias"), ("dropout", "--dropout"), ("slip", "--slip"),
                ("shards", "--shards"), ("shard_cell", "--shard-cell"),
                ("rebalance_every", "--rebalance-every"), ("shard_blocks", "--shard-blocks"))


def _fail(message: str) -> None:
    sys.stderr.write(f"launcher: error: {message}\n")
    raise SystemExit(2)


def spec_from_args(args: argparse.Namespace, command: str) -> RunSpec:
    """The run's checked spec, built once: from --spec FILE, or from the options (with
    their defaults); a bad one is one line on stderr and exit 2."""
    if args.spec is not None:
        given = [flag for dest, flag in SPEC_OPTIONS if getattr(args, dest, None) not in
                 (None, False, [], 0)]
        if given:
            _fail(f"--spec FILE holds the whole run: drop {given[0]} (or edit the file)")
        try:
            return RunSpec.load(args.spec)
        except SpecError as exc:
            _fail(str(exc))
    n_default, steps_default = RUN_DEFAULTS[command]
    n = args.n if args.n is not None else n_default
    steps = args.steps if args.steps is not None else steps_default
    if args.fixed_gains is not None and args.tuning != "fixed":
        _fail("--fixed-gains needs --tuning fixed")
    try:
        mode = args.control or "paper"
        control = ControlSpec(args.behaviour or "formation", args.tuning or "bso",
                              args.fixed_gains, default_filter(mode) if args.error_filter is None
                              else args.error_filter, 0.1 if args.switch_margin is None
                              else args.switch_margin, mode, args.ablate or (),
                              target_filter=getattr(args, "target_filter", None))
        inboxes = getattr(args, "record_inboxes", None)  # None: not given; "all": every robot
        record = RecordSpec(not getattr(args, "no_record", False),
                            None if inboxes == "all" else inboxes or INBOXES_DEFAULT)
        plan = plan_from_options(args.kill_leader_at, args.kill, args.drop, args.latency,
                                 args.jitter or 0, args.scenario) + _body_plan(args) \
            if hasattr(args, "kill") else FaultPlan()
        return RunSpec(n=n, steps=steps, seed=1 if args.seed is None else args.seed,
                       route=args.route or "straight", control=control, faults=plan,
                       clock=ClockSpec(getattr(args, "rate", None)), record=record,
                       processes=_shard_processes(args, ProcessSpec(
                           not getattr(args, "no_zygote", False),
                           getattr(args, "noop", False)))).check()
    except (FaultError, SpecError) as exc:
        _fail(str(exc))
    raise AssertionError("unreachable")


# -- world shards (docs/scaling.md) ----------------------------------------------------------
def _add_shard_options(p: argparse.ArgumentParser) -> None:
    from model.spec import MAX_SHARDS

    g = p.add_argument_group("world shards (docs/scaling.md)")
    g.add_argument("--shards", type=_positive_int("--shards", 1, MAX_SHARDS), default=None,
                   metavar="K", help="K world processes, each owning a region of the plane "
                   "(default 1: one world; lockstep only)")
    g.add_argument("--shard-cell", type=_float_in("--shard-cell", 0.05, 1e4, "in [0.05, 1e4]"),
                   default=None, metavar="M", help="side of the cells dealt to shards (default "
                   "10 m, the sensor range)")
    g.add_argument("--rebalance-every", type=_positive_int("--rebalance-every", 0),
                   default=None, metavar="T", help="re-cut the cells by robot counts every T "
                   "ticks (default 50; 0: never)")
    g.add_argument("--shard-blocks", type=_positive_int("--shard-blocks", 0, 1000),
                   default=None, metavar="B", help="runs of cells per shard, dealt round robin "
                   "(default 1: one contiguous region each; 0: a checkerboard of cells)")


def _shard_processes(args: argparse.Namespace, p: ProcessSpec) -> ProcessSpec:
    import dataclasses

    given = {f: getattr(args, a, None) for f, a in (
        ("shards", "shards"), ("shard_cell_m", "shard_cell"),
        ("rebalance_every", "rebalance_every"), ("shard_blocks", "shard_blocks"))}
    return dataclasses.replace(p, **{f: v for f, v in given.items() if v is not None})


def cmd_shard(args: argparse.Namespace) -> int:
    """One world shard alone, on a router, for a run spread over machines."""
    from world import shard

    _check_transport(args, *([args.connect] if args.connect else []))
    try:
        spec = RunSpec.load(args.spec)
    except SpecError as exc:
        _fail(str(exc))
    if not 0 <= args.shard < spec.processes.shards:
        _fail(f"--shard: shard {args.shard} is not in this run (0..{spec.processes.shards - 1})")
    return shard.main(["--spec", str(args.spec), "--run", args.run, "--shard", str(args.shard),
                       *_bus_args(args, f"shard-{args.shard}")])


def out_dir(args: argparse.Namespace, command: str, spec: RunSpec) -> Path:
    """The run's output folder, made now: one line and exit 2 if it cannot be used (an
    existing file, a path under a file, a place we may not write), nothing left behind."""
    out: Path = args.out or Path("runs") / f"{command}-n{spec.n}-s{spec.seed}"
    if out.exists() and not out.is_dir():
        _fail(f"--out {out} is a file, not a folder")
    made = [p for p in (out, *out.parents) if not p.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        for p in made:  # only what this call made, innermost first
            try:
                p.rmdir()
            except OSError:
                pass
        _fail(f"--out {out}: cannot write there ({exc.strerror or exc})")
    return out


def _add_record_options(p: argparse.ArgumentParser, skip: bool = True) -> None:
    if skip:
        p.add_argument("--no-record", action="store_true",
                       help="skip the Rerun recording DIR/run.rrd (written by default; "
                       "docs/recording.md)")
    p.add_argument("--record-inboxes", type=_inbox_ids, default=None,
                   metavar="IDS|all", help="robots whose inbox lines the recording draws "
                   f"(default {','.join(map(str, INBOXES_DEFAULT))}: the leader and robot 1; "
                   "all: every robot, a much larger file)")


# -- faults (docs/faults.md) ------------------------------------------------------------------
def _probability(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--drop must be a number, got {text!r}") from None
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"--drop must be in [0, 1], got {text}")
    return v


def _add_fault_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("faults (docs/faults.md)")
    g.add_argument("--kill-leader-at", type=_positive_int("--kill-leader-at", 0), default=None,
                   metavar="STEP", help="SIGKILL the robot leading at STEP")
    g.add_argument("--kill", action="append", default=[], metavar="ID@STEP",
                   help="SIGKILL robot ID at STEP (repeatable; ID may be 'leader')")
    g.add_argument("--drop", type=_probability, default=None, metavar="P",
                   help="lose each broadcast delivery with probability P, the whole run")
    g.add_argument("--latency", type=_positive_int("--latency", 0), default=None, metavar="D",
                   help="deliver every broadcast D ticks late, the whole run")
    g.add_argument("--jitter", type=_positive_int("--jitter", 0), default=None, metavar="J",
                   help="with --latency: plus a seeded uniform 0..J ticks per delivery")
    g.add_argument("--scenario", type=Path, default=None, metavar="FILE",
                   help="a TOML file of [[fault]] tables (scenarios/*.toml)")
    _add_body_fault_options(g)


def _add_body_fault_options(g: argparse._ArgumentGroup) -> None:
    """Sensor and wheel faults for the whole run (checked in model.faultplan)."""
    g.add_argument("--bias", default=None, metavar="R[,B]",
                   help="every detection's range off by R m (and bearing by B rad)")
    g.add_argument("--dropout", default=None, metavar="P",
                   help="lose each single detection with probability P (the broadcast "
                   "still arrives)")
    g.add_argument("--slip", default=None, metavar="REL[,ABS]",
                   help="wheel slip: applied v, w = command * (1 + REL z) (+ ABS z), z ~ N(0,1)")


def _body_plan(args: argparse.Namespace) -> FaultPlan:
    return body_plan_from_options(getattr(args, "bias", None), getattr(args, "dropout", None),
                                  getattr(args, "slip", None))


# -- end faults ------------------------------------------------------------------------------


def _seeds(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds must look like 1,2,3, got {text!r}") from None
    if not seeds or any(x < 0 for x in seeds):
        raise argparse.ArgumentTypeError(f"--seeds must be >= 0, got {text!r}")
    return seeds


def cmd_faults(args: argparse.Namespace) -> int:
    """The prepared fault suite (launcher/faultexp.py): table + plots in --out."""
    from launcher.faultexp import run_fault_suite

    out = args.out or Path("runs") / "faults"
    rows = run_fault_suite(out, args.jobs, args.engine, args.seeds, args.only,
                           progress=None if args.quiet else
                           lambda m: print(f"faults: {m}", file=sys.stderr))
    print(f"{len(rows)} runs; table in {out}/faults.md, plots in {out}/faults_*.png")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from launcher.report import summary_lines

    spec = _with_controller(args, spec_from_args(args, "simulate"))
    out = out_dir(args, "simulate", spec)
    bar = Progress(spec.steps, "simulate", enabled=False if args.quiet else None)
    summary = run_inprocess(spec, out, lambda k, e: bar.update(
        k, f"err {'n/a' if e != e else f'{e:.3f}'} m"), command_line=_command_line())
    bar.close()
    for line in summary_lines(summary):
        print(line)
    print(f"outputs in {out}/ (spec.json, summary.json, swarm.csv, robots.csv, poses.csv"
          f"{', run.rrd' if spec.record.enabled else ''})")
    errors = summary.get("controller_errors") or []
    for e in errors:
        print(f"simulate: robot {e['id']} failed at tick {e['tick']}: {e['reason']}",
              file=sys.stderr)
    return 1 if errors else 0


def _command_line() -> str:
    from world.recording import command_line

    return command_line()


def _float_in(name: str, lo: float, hi: float, what: str):  # type: ignore[no-untyped-def]
    """An argparse type: a float with lo < v <= hi, else one line saying `what`."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not lo < v <= hi:
            raise argparse.ArgumentTypeError(f"{name} must be {what}, got {text}")
        return v
    return parse


def _unit_float(name: str):  # type: ignore[no-untyped-def]
    return _float_in(name, 0.0, 1.0, "in (0, 1]")


def _positive_float(name: str):  # type: ignore[no-untyped-def]
    return _float_in(name, 0.0, 1e6, "> 0")


def cmd_spawn(args: argparse.Namespace) -> int:
    from launcher.spawn import SpawnConfig, spawn

    spec = _with_controller(args, spec_from_args(args, "spawn"))
    out = out_dir(args, "spawn", spec)
    return spawn(SpawnConfig(spec, out, quiet=args.quiet, command_line=_command_line(),
                             router=args.bus_router))


def _add_bus_router_option(p: argparse.ArgumentParser) -> None:
    """--bus-router: which process of `launcher spawn` is the run's Zenoh router."""
    p.add_argument("--bus-router", choices=("world", "launcher"), default="world",
                   help="the run's Zenoh router: the world process (default: no hop between "
                   "the world and the robots) or the launcher (one more hop, the layout "
                   "before; docs/performance.md)")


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


def _bus_args(args: argparse.Namespace, who: str = "") -> list[str]:
    """How process `who` (wire/access.py identity) finds the bus: the user's Zenoh config,
    a private client config with its TLS identity (--pki), or the plain endpoint."""
    if args.zenoh_config is not None:
        return ["--zenoh-config", str(args.zenoh_config)]
    if getattr(args, "pki", None) is not None:
        import atexit
        import shutil
        import tempfile

        from launcher.pki import tls_files
        from wire.zsession import client_json, write_private

        if not hasattr(args, "_private"):
            args._private = Path(tempfile.mkdtemp(prefix="bso-bus-"))  # mode 0700
            atexit.register(shutil.rmtree, args._private, True)
        try:
            tls = tls_files(args.pki, who)
        except FileNotFoundError as exc:
            _fail(f"--pki: {exc}")
        path = write_private(args._private / f"{who}.json5", client_json(args.connect, tls=tls))
        return ["--zenoh-config", str(path)]
    return ["--connect", args.connect]


LOOPBACK = ("127.", "localhost", "[::1]")


def _check_transport(args: argparse.Namespace, *endpoints: str) -> None:
    """Across hosts the bus is mutual TLS (--pki DIR, tls/ endpoints); plain tcp beyond this
    machine needs --insecure (docs/security.md). One line and exit 2 otherwise."""
    if getattr(args, "zenoh_config", None) is not None:
        return
    for ep in endpoints:
        proto, _, addr = ep.partition("/")
        if args.pki is not None and proto != "tls":
            _fail(f"--pki needs tls/ endpoints, got {ep}")
        if args.pki is None and proto == "tls":
            _fail(f"{ep}: tls needs --pki DIR (launcher pki makes one)")
        if proto == "tcp" and not addr.startswith(LOOPBACK) and not args.insecure:
            _fail(f"{ep}: plain tcp across hosts is unauthenticated; give --pki DIR "
                  "(mutual TLS) or --insecure")
    if args.pki is not None and args.insecure:
        _fail("give --pki DIR or --insecure, not both")


def _saved_spec(args: argparse.Namespace, command: str) -> tuple[RunSpec, Path, Path]:
    """For the processes of a run spread over machines: the spec (from --spec FILE or the
    options), the output folder and the spec file the processes read."""
    spec = _with_controller(args, spec_from_args(args, command))
    out = out_dir(args, command, spec)
    path = out / "spec.json"
    spec.save(path)
    return spec, out, path


def cmd_world(args: argparse.Namespace) -> int:
    """The world process alone (docs/protocol.md); process faults act in the world only."""
    from world import node

    _check_transport(args, *([args.connect] if args.connect else []))
    spec, out, path = _saved_spec(args, "world")
    argv = ["--spec", str(path), "--run", args.run, *_bus_args(args, "world"), "--out", str(out),
            "--ready-timeout", str(args.ready_timeout)]
    if args.wait_recorder:
        argv += ["--wait-recorder"]
    return node.main(argv)


def cmd_record(args: argparse.Namespace) -> int:
    """The recorder alone, on a router, for a run spread over machines (docs/recording.md)."""
    from world import recorder

    _check_transport(args, *([args.connect] if args.connect else []))
    spec, out, path = _saved_spec(args, "record")
    return recorder.main(["--spec", str(path), "--run", args.run, *_bus_args(args, "recorder"),
                          "--out",
                          str(out / "run.rrd"), "--command-line", _command_line()])


def cmd_robots(args: argparse.Namespace) -> int:
    """Start the given robot ids as child processes here and wait for them. They read the
    run's spec file (the one `launcher world` saved, copied here, or `--spec FILE`)."""
    import os
    import subprocess

    _check_transport(args, *([args.connect] if args.connect else []))
    try:
        spec = RunSpec.load(args.spec)
    except SpecError as exc:
        _fail(str(exc))
    bad_ids = [i for i in args.ids if i >= spec.n]
    if bad_ids:
        _fail(f"--ids: robot {bad_ids[0]} is not in this run (0..{spec.n - 1})")
    procs = []
    for i in args.ids:
        argv = [sys.executable, "-m", "agents.node", "--id", str(i), "--spec", str(args.spec),
                "--run", args.run, *_bus_args(args, f"robot-{i}"), "--parent-pid",
                str(os.getpid())]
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


def _host(text: str) -> tuple[str, str]:
    name, sep, addr = text.partition("=")
    if not sep or not name.replace("-", "").isalnum() or not addr:
        raise argparse.ArgumentTypeError(f"--host must look like NAME=ADDR, got {text!r}")
    return name, addr


def cmd_pki(args: argparse.Namespace) -> int:
    from launcher.pki import make_pki

    if (args.dir / "ca.key").exists() or (args.dir.exists() and not args.dir.is_dir()):
        _fail(f"{args.dir} already holds a PKI (or is a file): choose a new folder")
    try:
        made = make_pki(args.dir, args.n, dict(args.host), args.shards)
    except OSError as exc:
        _fail(f"{args.dir}: {exc.strerror or exc}")
    print(f"launcher: CA and {len(made)} certificates in {args.dir}/ (ca.key stays here)")
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    """A standalone Zenoh router (no zenohd needed) for runs across machines."""
    import time

    from wire.proc import stop_event
    from wire.zsession import open_session, router_config

    _check_transport(args, args.listen, *args.connect)
    security = None
    if args.pki is not None:
        from launcher.pki import routers_in, tls_files
        from wire.access import acl_config, roster
        from wire.zsession import RouterSecurity

        if args.name is None or args.run is None or args.spec is None:
            _fail("--pki needs --name NAME (its certificate router-NAME), --run and --spec")
        try:
            spec = RunSpec.load(args.spec)
            tls = tls_files(args.pki, f"router-{args.name}")
        except (SpecError, FileNotFoundError) as exc:
            _fail(str(exc))
        acl = acl_config(args.run, roster(spec.n, spec.processes.shards), routers_in(args.pki),
                         by="cert_common_names", shards=spec.processes.shards)
        security = RouterSecurity(acl=acl, tls=tls)
    stop = stop_event()
    s = open_session(router_config(args.listen, args.connect, security))
    meshed = f", meshed with {', '.join(args.connect)}" if args.connect else ""
    print(f"launcher: router listening on {args.listen}{meshed}", file=sys.stderr, flush=True)
    while not stop.is_set():
        time.sleep(0.2)
    s.close()
    return 0


def _endpoint(text: str) -> str:
    proto, _, rest = text.partition("/")
    host, sep, port = rest.rpartition(":")
    if proto not in ("tcp", "tls") or not sep or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"endpoint must look like tcp/HOST:PORT or "
                                         f"tls/HOST:PORT, got {text!r}")
    return text


def _add_security_options(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--pki", type=Path, default=None, metavar="DIR",
                   help="mutual TLS with the certificates of `launcher pki DIR` (tls/ "
                   "endpoints; docs/security.md)")
    g.add_argument("--insecure", action="store_true",
                   help="allow plain tcp beyond this machine: no authentication, no access "
                   "control")


def _add_bus_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", required=True, help="run id shared by the world and its robots")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--connect", type=_endpoint,
                   help="Zenoh router endpoint, e.g. tcp/10.0.0.5:7447")
    g.add_argument("--zenoh-config", type=Path, help="a standard Zenoh JSON5 config file")
    _add_security_options(p)


def cmd_view(args: argparse.Namespace) -> int:
    """Open a run's recording in the Rerun viewer, or print the command without a display;
    `--web`: serve it to the web viewer (launcher/webview.py) until Ctrl-C."""
    import os
    import shutil
    import subprocess

    path = args.dir / "run.rrd" if args.dir.is_dir() else args.dir
    if not path.is_file():
        sys.stderr.write(f"launcher: error: no recording at {path}\n")
        return 2
    rerun = shutil.which("rerun")
    if args.web:
        return _view_web(path, args.web_port)
    cmd = [rerun or "rerun", str(path)]
    if rerun is None or not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        why = "rerun is not on PATH" if rerun is None else "no display ($DISPLAY)"
        print(f"{why}; open it with:\n  rerun {path}\nor in a browser (web viewer):\n"
              f"  launcher view --web {path}")
        return 0
    subprocess.Popen(cmd, stdin=subprocess.DEVNULL, start_new_session=True)
    print(f"launcher: opened {path} in the Rerun viewer")
    return 0


def _view_web(path: Path, port: int) -> int:
    """The web viewer on `port`, fetching the file itself over HTTP from a server here (not
    through `rerun --web-viewer FILE`'s gRPC server: docs/recording.md, load time)."""
    import os
    import signal
    import subprocess

    from launcher.webview import serve_files
    from world.recording import rerun_binary

    files = serve_files([path])
    viewer = subprocess.Popen([rerun_binary(), "--web-viewer", "--web-viewer-port", str(port),
                               files.urls[0]], stdin=subprocess.DEVNULL,
                              start_new_session=True)  # Ctrl-C is ours to pass on
    from urllib.parse import quote

    print(f"launcher: the web viewer: http://127.0.0.1:{port}/?url={quote(files.urls[0], '')} "
          f"(the file at {files.urls[0]}; Ctrl-C ends it)", flush=True)
    try:
        return viewer.wait()
    except KeyboardInterrupt:
        return 0
    finally:
        if viewer.poll() is None:
            os.killpg(viewer.pid, signal.SIGTERM)
            viewer.wait()
        files.close()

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
    ex.add_argument("--cases", default=None, metavar="A,B",
                    help="robustness: the cases to run (default: all but the slow ones; "
                    "docs/robust.md)")
    ex.add_argument("--controllers", default=None, metavar="A,B",
                    help="robustness: the controllers to compare (default paper, "
                    "paper+filter, robust, robust fixed); baselines: only these rows "
                    "(e.g. 'robust bso,robust fixed')")
    ex.add_argument("--merge", action="store_true",
                    help="robustness, baselines: add the rows to those already in --out DIR "
                    "(a row of the same run replaced) and redo its tables")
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

    if args.name == "optimizers":  # launcher/optimizers.py: paired seeds 1..runs
        return _optimizers(args)
    if args.name == "robustness":
        return _robustness(args)
    if args.name == "faults":  # the fault suite (launcher/faultexp.py), seeds 1..runs
        if args.sizes not in (None, (11,)) or args.steps or args.replot:
            sys.stderr.write("launcher: error: experiment faults runs its own scenarios "
                             "(N = 11): --sizes, --steps and --replot do not apply\n")
            return 2
        args.seeds = tuple(range(1, (args.runs or DEFAULT_RUNS["faults"]) + 1))
        args.only = None
        args.jobs = args.jobs or 1
        args.out = args.out or Path("runs") / "experiment-faults"
        return cmd_faults(args)
    jobs = args.jobs or ((os.cpu_count() or 1) if args.engine == "inprocess" else 1)
    runs = args.runs or DEFAULT_RUNS[args.name]
    sizes = args.sizes or DEFAULT_SIZES[args.name]
    out = args.out or Path("runs") / f"experiment-{args.name}"
    if args.replot:
        if not (out / "experiment.json").exists():
            sys.stderr.write(f"launcher: error: --replot: no finished experiment in {out}\n")
            return 2
        return replot(ExperimentConfig(args.name, out, runs, sizes, jobs))
    ctls, merge = _baseline_rows(args)
    cmd = (f"launcher experiment {args.name} --runs {runs} --sizes {','.join(map(str, sizes))} "
           f"--jobs {jobs} --engine {args.engine}"
           + (f" --steps {args.steps}" if args.steps else "")
           + (f" --controllers '{','.join(ctls)}'" if ctls else "")
           + (" --merge" if merge else "") + f" --out {out}")
    return run_experiment(ExperimentConfig(
        name=args.name, out=out, runs=runs, sizes=sizes, jobs=jobs, engine=args.engine,
        steps=args.steps, quiet=args.quiet, command=cmd, controllers=ctls, merge=merge))


def _baseline_rows(args: argparse.Namespace) -> tuple[tuple[str, ...] | None, bool]:
    """--controllers and --merge of `experiment baselines` (checked; other experiments of
    launcher/experiments.py take neither)."""
    from launcher.experiments import BASELINE_VARIANTS

    if args.name != "baselines":
        if args.controllers or args.merge:
            _fail(f"experiment {args.name} takes no --controllers or --merge")
        return None, False
    ctls = tuple(args.controllers.split(",")) if args.controllers else None
    for c in ctls or ():
        if c not in BASELINE_VARIANTS:
            _fail(f"unknown baselines controller {c!r}; controllers: "
                  f"{', '.join(BASELINE_VARIANTS)}")
    return ctls, args.merge


def _robustness(args: argparse.Namespace) -> int:
    import os

    from launcher import robustness as rb

    if args.engine != "inprocess" or args.replot:
        _fail("experiment robustness runs in-process and has no --replot")
    cases = tuple(args.cases.split(",")) if args.cases else rb.DEFAULT_CASES
    ctls = tuple(args.controllers.split(",")) if args.controllers else rb.DEFAULT_CONTROLLERS
    sizes = args.sizes or (11, 21)
    runs = args.runs or 10
    try:
        plan = rb.plan(cases, ctls, sizes, runs, args.steps)
    except ValueError as exc:
        _fail(str(exc))
    out = args.out or Path("runs") / "experiment-robustness"
    jobs = args.jobs or os.cpu_count() or 1
    cmd = (f"launcher experiment robustness --cases '{','.join(cases)}' --controllers "
           f"'{','.join(ctls)}' --sizes {','.join(map(str, sizes))} --runs {runs}"
           + (f" --steps {args.steps}" if args.steps else ""))
    partial = out / rb.PARTIAL  # rows saved as they end: a stopped experiment resumes
    saved = rb.done_rows(partial)
    again = sum(1 for r in plan if rb.run_key(r) in saved)
    if again:
        print(f"resuming: {again} of {len(plan)} runs already done ({partial})")
    progress = None if args.quiet else Progress(len(plan), "robustness")
    rows = rb.run_all(plan, jobs, lambda k, n: progress.update(k) if progress else None,
                      partial)
    if progress:
        progress.close()
    rb.write(out, rows, cmd, merge=args.merge)
    partial.unlink(missing_ok=True)
    print(f"{len(rows)} runs; table in {out}/robustness.md, figure {out}/robustness.png")
    return 0


def _optimizers(args: argparse.Namespace) -> int:
    import os

    from launcher import optimizers
    from launcher.experiments import DEFAULT_RUNS, DEFAULT_SIZES

    if args.engine != "inprocess" or args.replot:
        _fail("experiment optimizers runs in-process (it reads each robot's tuner) and has no "
              "--replot")
    out = args.out or Path("runs") / "experiment-optimizers"
    runs = args.runs or DEFAULT_RUNS["optimizers"]
    rows = optimizers.run(out, runs, args.sizes or DEFAULT_SIZES["optimizers"],
                          args.jobs or os.cpu_count() or 1,
                          None if args.quiet else lambda m: print(f"optimizers: {m}",
                                                                  file=sys.stderr),
                          args.steps)
    print(f"{len(rows)} runs; table in {out}/optimizers.md, figure {out}/optimizers.png")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="launcher", description="bso-swarm: BSO-tuned V formation "
                           "of unicycle robots, in one process or one process per robot")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    sim = sub.add_parser("simulate", help="world and all robots in one process (deterministic)")
    _add_run_options(sim, default_n=11, default_steps=1000)
    _add_controller_options(sim)
    _add_record_options(sim)
    _add_fault_options(sim)
    sim.set_defaults(func=cmd_simulate)
    sp = sub.add_parser("spawn", help="one OS process per robot over Zenoh (the world is the "
                        "router)")
    _add_run_options(sp, default_n=21, default_steps=600)
    _add_controller_options(sp)
    _add_record_options(sp)
    _add_fault_options(sp)
    sp.add_argument("--rate", type=_positive_float("--rate"), default=None,
                    help="real-time mode: ticks per second on the wall clock (default: "
                    "lockstep)")
    sp.add_argument("--noop", action="store_true",
                    help="benchmark ceiling: robots answer with a canned outbox, no work")
    sp.add_argument("--no-zygote", action="store_true",
                    help="start each robot with its own interpreter instead of forking it "
                    "from the preloaded fork server (slower start, more memory)")
    _add_shard_options(sp)
    _add_bus_router_option(sp)
    sp.set_defaults(func=cmd_spawn)
    wo = sub.add_parser("world", help="the world process alone, connected to a router")
    _add_run_options(wo, default_n=21, default_steps=600)
    _add_controller_options(wo)
    _add_fault_options(wo)
    _add_bus_options(wo)
    wo.add_argument("--rate", type=_positive_float("--rate"), default=None)
    wo.add_argument("--ready-timeout", type=_positive_float("--ready-timeout"), default=60.0)
    wo.add_argument("--wait-recorder", action="store_true",
                    help="start ticking only once `launcher record` is on the bus")
    _add_shard_options(wo)
    wo.set_defaults(func=cmd_world)
    sh = sub.add_parser("shard", help="one world shard alone, connected to a router "
                        "(a run with --shards K across machines)")
    sh.add_argument("--shard", type=_positive_int("--shard", 0), required=True, metavar="S")
    sh.add_argument("--spec", type=Path, required=True, metavar="FILE",
                    help="the run's spec.json (written by `launcher world` in its --out)")
    _add_bus_options(sh)
    sh.set_defaults(func=cmd_shard)
    rc = sub.add_parser("record", help="the recorder alone, connected to a router: writes "
                        "DIR/run.rrd of a `launcher world` run")
    _add_run_options(rc, default_n=21, default_steps=600)
    _add_record_options(rc, skip=False)
    _add_bus_options(rc)
    rc.set_defaults(func=cmd_record)
    ro = sub.add_parser("robots", help="a group of robot processes, connected to a router")
    ro.add_argument("--ids", type=_ids, required=True, help="robot ids, e.g. 0-10,12")
    ro.add_argument("--spec", type=Path, required=True, metavar="FILE",
                    help="the run's spec.json (written by `launcher world` in its --out)")
    _add_bus_options(ro)
    ro.set_defaults(func=cmd_robots)
    from launcher.faultexp import SCENARIOS

    fx = sub.add_parser("faults", help="the prepared fault suite: table and plots")
    fx.add_argument("--out", type=Path, default=None, help="output folder (default runs/faults)")
    fx.add_argument("--jobs", type=_positive_int("--jobs", 1, 64), default=1)
    fx.add_argument("--engine", choices=("inprocess", "distributed"), default="inprocess")
    fx.add_argument("--seeds", type=_seeds, default=(1,), help="e.g. 1,2,3 (default 1)")
    fx.add_argument("--only", choices=sorted(SCENARIOS), action="append", default=None,
                    help="run only this scenario (repeatable)")
    fx.add_argument("--quiet", action="store_true")
    fx.set_defaults(func=cmd_faults)
    rt = sub.add_parser("router", help="a standalone Zenoh router (instead of zenohd)")
    rt.add_argument("--listen", type=_endpoint, required=True, help="tcp/HOST:PORT")
    rt.add_argument("--connect", type=_endpoint, action="append", default=[],
                    metavar="tcp/HOST:PORT", help="another host's router to mesh with "
                    "(repeatable; router to router, Zenoh routes between them)")
    rt.add_argument("--name", default=None, help="with --pki: this host's name (its "
                    "certificate router-NAME)")
    rt.add_argument("--run", default=None, help="with --pki: the run whose ACL it enforces")
    rt.add_argument("--spec", type=Path, default=None, help="with --pki: the run's spec.json")
    _add_security_options(rt)
    pk = sub.add_parser("pki", help="a CA and one certificate per process and host of a run "
                        "across machines (mutual TLS, docs/security.md)")
    pk.add_argument("dir", type=Path)
    pk.add_argument("--n", type=_positive_int("--n", 1, MAX_ROBOTS), required=True)
    pk.add_argument("--host", action="append", default=[], type=_host, required=True,
                    metavar="NAME=ADDR", help="a host whose router gets a certificate "
                    "(repeatable), ADDR as the others reach it")
    pk.add_argument("--shards", type=_positive_int("--shards", 1, 64), default=1, metavar="K",
                    help="certificates for K world shards too (shard-0..K-1)")
    pk.set_defaults(func=cmd_pki)
    rt.set_defaults(func=cmd_router)
    vw = sub.add_parser("view", help="open a run's recording (DIR/run.rrd) in the Rerun viewer")
    vw.add_argument("dir", type=Path, help="a run's output folder, or an .rrd file")
    vw.add_argument("--web", action="store_true", help="serve it to the web viewer (a "
                    "browser) instead, the file fetched by the viewer itself over HTTP")
    vw.add_argument("--web-port", type=_positive_int("--web-port", 1, 65535), default=9090,
                    help="the web viewer's port (default 9090)")
    vw.set_defaults(func=cmd_view)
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
