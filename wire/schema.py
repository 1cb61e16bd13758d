"""The field tables of every message on the bus: the one description of the wire format.

Each message is a tuple of `Field`s (name, type, bounds or choices, unit, meaning, the paper's
quantity). From these tables come the broadcast checks (`wire.messages.BC_SPEC`), the field
sets the decoders demand, the status decoder (`wire.status`) and the field section of
docs/protocol.md (`wire.docs`). tests/test_schema.py checks that the TypedDicts of
`wire.types`, the hand-written hot-path decoders of `wire.messages` and these tables agree,
bound by bound.

Equation numbers are those of /work/shared/paper.tex in order of appearance: (1) the unicycle
model, (2) range and bearing to a neighbour, (5) the tracking errors in the follower's frame,
(10) the PID gain vector K_gamma.
"""

from __future__ import annotations

from dataclasses import dataclass

SCHEMA_VERSION = 2  # 2: broadcast fields chain, wll, wlr and world/tick "absent" (session 3-4)
MAX_MESSAGE_BYTES = 256 * 1024  # ~40x the largest honest inbox at N = 101 all in range
MAX_TRUTH_BYTES = 1 << 20  # the zenoh link limit (a tick of N = 1000 is ~0.2 MB)
MAX_STATUS_BYTES = MAX_MESSAGE_BYTES  # an arrive fault's detail lists a pose per robot
MAX_ROBOTS = 4096
MAX_ID = 65535
SEQ_MAX = 2**62  # sequence numbers and ticks: never reached, but bounded
EPOCH_MAX = 2**31  # leadership epochs saturate here (agents/election.py)
LIMIT_ABS = 1e9  # any float beyond this is nonsense for this world
ANGLE_ABS = 4.0  # headings are wrapped to [-pi, pi); anything beyond +-4 rad is not one
MAX_REASON_CHARS = 1000  # a failed status's reason: one line
USER_BC_MAX_BYTES = 1024  # a user controller's broadcast, msgpack-encoded (agents/api.py)
USER_TEL_MAX = 32  # numbers in a user controller's telemetry
USER_NAME_MAX = 32  # characters of a user telemetry name
USER_VALUES_MAX = 64  # numbers per robot a world/tick carries of a user's outbox
ROLES = ("leader", "follower")
STATUS_EVENTS = ("ready", "progress", "fault", "done", "failed", "controller_error")
# world.faults event kinds: a fault kind of model.faultplan.KINDS, or the end of one
FAULT_EVENT_KINDS = ("crash", "pause", "resume", "restart", "drop", "drop_end", "latency",
                     "latency_end", "partition", "heal", "noise", "noise_end", "arrive",
                     "badactor", "bias", "bias_end", "dropout", "dropout_end", "actuation",
                     "actuation_end")


@dataclass(frozen=True)
class Field:
    """One field of a message.

    type: int, float, float|null, bool, str, list[float], list[int], object (a JSON map),
    list (of the entries a docs line describes) or bytes (a binary array). Numbers lie in
    [lo, hi] (for list[int], each element); `length` is the exact length of a list[float],
    `max_len` the largest length of a str or list[int]; `choices` lists a str's values."""

    name: str
    type: str
    lo: float | None = None
    hi: float | None = None
    unit: str = ""
    meaning: str = ""
    paper: str = ""
    choices: tuple[str, ...] = ()
    length: int | None = None
    max_len: int | None = None


F = Field
BROADCAST: tuple[Field, ...] = (
    F("role", "str", choices=ROLES, meaning="the role this robot claims"),
    F("heading", "float", -ANGLE_ABS, ANGLE_ABS, "rad", "own compass heading", "alpha_i, (1)"),
    F("side", "int", -1, 1, "", "wing: +1 left, -1 right, 0 none"),
    F("lh", "float|null", -ANGLE_ABS, ANGLE_ABS, "rad",
      "relayed leader heading (null: none heard)", "theta_l, (3)"),
    F("lseq", "int", -1, SEQ_MAX, "",
      "the leader's sequence number as relayed: freshness; -1 exactly when lh is null"),
    F("hops", "int", -1, MAX_ROBOTS, "", "relay hops from the leader"),
    F("target", "int", -1, MAX_ID, "", "id of the robot followed, -1 none"),
    F("tdist", "float", -1.0, LIMIT_ABS, "m", "range to the target, -1 none", "l_ij, (2)"),
    F("prog", "float", 0.0, LIMIT_ABS, "m", "relayed route progress"),
    F("formed", "bool", meaning="tracking its slot closely (the leader: always)"),
    F("lx", "float|null", -LIMIT_ABS, LIMIT_ABS, "m",
      "relayed offset to the leader, compass frame, x; null with lh"),
    F("ly", "float|null", -LIMIT_ABS, LIMIT_ABS, "m", "the same, y; null with lh"),
    F("epoch", "int", 0, EPOCH_MAX, "",
      "leadership epoch of the claim held or relayed (in an election: the epoch elected for)"),
    F("lid", "int", -1, MAX_ID, "", "id of that leader, -1 exactly when lh is null"),
    F("cand", "int", -1, MAX_ID, "",
      "candidate supported in a leader election, -1 outside one (docs/faults.md)"),
    F("crank", "int", -1, MAX_ROBOTS, "", "that candidate's rank, -1 exactly with cand"),
    F("chain", "int", 0, MAX_ROBOTS, "",
      "formed robots of my wing from me outwards, me included (0 if not formed; leader 0)"),
    F("wll", "int", -1, MAX_ROBOTS, "",
      "the leader's left wing length as relayed with lh, -1 unknown (docs/method.md)"),
    F("wlr", "int", -1, MAX_ROBOTS, "", "the same, right wing"),
)
# A user controller's broadcast (`--controller`, agents/api.py) travels in this envelope
# instead of BROADCAST: the world reads the fields it scores and records (the formation
# the controller declares), the robots hear `u`. One run uses one of the two forms.
USER_BROADCAST: tuple[Field, ...] = (
    F("role", "str", choices=ROLES, meaning="the role it declares (Action.leader)"),
    F("side", "int", -1, 1, "", "the wing it declares: +1 left, -1 right, 0 none"),
    F("target", "int", -1, MAX_ID, "", "the robot whose slot it declares to track, -1 none"),
    F("epoch", "int", 0, 0, "", "always 0 (no election protocol)"),
    F("lid", "int", -1, MAX_ID, "", "its own id if it declares the lead, else -1"),
    F("cand", "int", -1, -1, "", "always -1 (no election protocol)"),
    F("u", "object", meaning=f"the controller's own broadcast: a map with str keys of at most "
      f"{USER_BC_MAX_BYTES} bytes msgpack-encoded; neighbours receive it as sent"),
)
TELEMETRY: tuple[Field, ...] = (
    F("e", "list[float]|null", -LIMIT_ABS, LIMIT_ABS, "m, m, rad",
      "own tracking error (null: not tracking)", "e_x, e_y, e_theta, (5)", length=3),
    F("gains", "list[float]|null", -LIMIT_ABS, LIMIT_ABS, "",
      "PID gains kxp kxi kxd kyp kyi kyd ktp kti ktd (null: not tracking)",
      "K_gamma, (10)", length=9),
    F("fbest", "float|null", -LIMIT_ABS, LIMIT_ABS, "", "best fitness of the BSO tuner",
      "BSO-OS fitness"),
    F("fmean", "float|null", -LIMIT_ABS, LIMIT_ABS, "", "mean fitness of its population",
      "BSO-OS fitness"),
)
USER_TELEMETRY_EXTRA: tuple[Field, ...] = (
    F("u", "object", meaning=f"a user controller's telemetry (then e, gains, fbest and fmean "
      f"are null): at most {USER_TEL_MAX} finite numbers by names of at most {USER_NAME_MAX} "
      "characters; recorded, never forwarded"),
)
OUTBOX: tuple[Field, ...] = (
    F("id", "int", 0, MAX_ID, "", "sender; must match the id in the key"),
    F("seq", "int", 0, SEQ_MAX, "", "per-sender sequence number"),
    F("tick", "int", 0, SEQ_MAX, "", "the tick answered"),
    F("cmd", "list[float]", -LIMIT_ABS, LIMIT_ABS, "m/s, rad/s", "command [v, w]",
      "v, omega, (1)", length=2),
    F("bc", "broadcast", meaning="what the robot's neighbours receive next tick (below)"),
    F("tel", "telemetry", meaning="for the world's log only, never forwarded (below)"),
)
DETECTION: tuple[Field, ...] = (
    F("j", "int", 0, MAX_ID, "", "id of a robot within sensor range"),
    F("range", "float", 0.0, LIMIT_ABS, "m", "range to it (optionally noisy)", "l_ij, (2)"),
    F("bearing", "float", -ANGLE_ABS, ANGLE_ABS, "rad", "bearing to it, own frame",
      "phi_ij, (2)"),
)
INBOX: tuple[Field, ...] = (
    F("to", "int", 0, MAX_ID, "", "recipient; must be the subscriber"),
    F("seq", "int", 0, SEQ_MAX, "", "per-sender sequence number"),
    F("tick", "int", 0, SEQ_MAX, "", "the tick"),
    F("t", "float", 0.0, LIMIT_ABS, "s", "simulated time"),
    F("heading", "float", -ANGLE_ABS, ANGLE_ABS, "rad", "own compass heading", "alpha_i, (1)"),
    F("det", "list", meaning="[j, range, bearing] of exactly the robots within sensor range",
      max_len=MAX_ROBOTS),
    F("bc", "list", meaning="[j, broadcast]: the last broadcasts of exactly those robots "
      "(sent the tick before)", max_len=MAX_ROBOTS),
)
TRUTH: tuple[Field, ...] = (
    F("tick", "int", 0, SEQ_MAX, "", "the tick"),
    F("t", "float", 0.0, LIMIT_ABS, "s", "simulated time"),
    F("poses", "bytes", unit="m, m, rad",
      meaning="float64 N x 3: x, y, theta of every body before the tick's move",
      paper="x_i, y_i, alpha_i, (1)"),
    F("alive", "list[int]", 0, MAX_ROBOTS - 1, "", "ids the world served this tick",
      max_len=MAX_ROBOTS),
    F("outs", "bytes", meaning="float64, one row of the outbox columns (below) per outbox "
      "integrated, sorted by id; NaN for none"),
    F("det", "bytes", meaning="int32: per robot the ids whose broadcast its inbox carried "
      "(after drops, delays and partitions), robot after robot"),
    F("det_n", "bytes", meaning="int32 N: how many ids of det each robot got"),
    F("msgs", "list[int]", 0, SEQ_MAX, "", "the world's cumulative counters sent, delivered, "
      "late, invalid, missed", length=5),
    F("wall_s", "float", 0.0, LIMIT_ABS, "s", "wall-clock seconds since the first tick"),
    F("absent", "list[int]", 0, MAX_ROBOTS - 1, "", "ids of bodies not in the world (crashed "
      "with remove, or not arrived yet: docs/faults.md)", max_len=MAX_ROBOTS),
    F("user", "object", meaning="a user controller's run: per robot id (a str) the numbers its "
      "outbox carried, `broadcast/NAME` and `telemetry/NAME` (docs/controllers.md); {} else"),
)
OUT_ROW: tuple[Field, ...] = (
    F("id", "float", 0, MAX_ID, "", "robot id"),
    F("leader", "float", 0, 1, "", "1 if its broadcast claims the lead"),
    F("side", "float", -1, 1, "", "its wing"),
    F("target", "float", -1, MAX_ID, "", "id followed, -1 none"),
    F("v", "float", unit="m/s", meaning="forward speed commanded", paper="v, (1)"),
    F("w", "float", unit="rad/s", meaning="turn rate commanded", paper="omega, (1)"),
    *(F(f"k{a}{b}", "float", meaning=f"PID gain {b} of the {a} error (NaN: none)",
        paper="K_gamma, (10)") for a in ("x", "y", "t") for b in ("p", "i", "d")),
    F("fbest", "float", meaning="BSO best fitness (NaN: none)"),
    F("fmean", "float", meaning="BSO mean fitness (NaN: none)"),
    F("epoch", "float", 0, EPOCH_MAX, "", "leadership epoch (an integer)"),
)
STATUS: dict[str, tuple[Field, ...]] = {
    "ready": (F("ready_s", "float", 0.0, LIMIT_ABS, "s",
                "from the world's start until every robot (and the recorder) was up"),),
    "progress": (
        F("step", "int", 0, SEQ_MAX, "", "ticks done"),
        F("steps", "int", 0, SEQ_MAX, "", "ticks of the run"),
        F("sim_time_s", "float", 0.0, LIMIT_ABS, "s", "simulated time"),
        F("mean_error_m", "float|null", 0.0, LIMIT_ABS, "m",
          "mean formation error of the tick (null: none yet)"),
        F("ticks_per_s", "float", 0.0, LIMIT_ABS, "1/s", "ticks per wall-clock second"),
        F("late_ticks", "int", 0, SEQ_MAX, "",
          "ticks so far integrated without some robot's outbox"),
    ),
    "fault": (
        F("step", "int", 0, SEQ_MAX, "", "tick at which the fault fired"),
        F("t_s", "float", 0.0, LIMIT_ABS, "s", "its simulated time"),
        F("kind", "str", choices=FAULT_EVENT_KINDS, meaning="fault event kind (docs/faults.md)"),
        F("ids", "list[int]", 0, MAX_ID, "", "robots it affects", max_len=MAX_ROBOTS),
        F("detail", "object", meaning="kind-specific detail (world/faults.py), JSON map"),
        F("fault", "int", 0, EPOCH_MAX, "", "index of the fault in the plan"),
    ),
    "done": (
        F("steps", "int", 0, SEQ_MAX, "", "ticks done"),
        F("interrupted", "bool", meaning="stopped before the last tick"),
    ),
    "failed": (
        F("reason", "str", meaning="one line", max_len=MAX_REASON_CHARS),
        F("missing", "list[int]", 0, MAX_ID, "", "robots not up", max_len=MAX_ROBOTS),
    ),
    # published by a robot process on bso/R/robot/i/status (not by the world), once, just
    # before it exits with EXIT_CONTROLLER_ERROR (wire/status.py)
    "controller_error": (
        F("id", "int", 0, MAX_ID, "", "the robot whose controller failed"),
        F("tick", "int", 0, SEQ_MAX, "", "the tick it failed at"),
        F("reason", "str", meaning="one line: file:line of the controller's code and the error",
          max_len=MAX_REASON_CHARS),
    ),
}
del F
