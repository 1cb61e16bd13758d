"""The Zenoh key space of a run (docs/protocol.md). Every key of run R starts with bso/R/.

    bso/R/robot/<id>/in      world -> robot <id>: its inbox (the only key a robot subscribes)
    bso/R/robot/<id>/out     robot <id> -> world: its outbox
    bso/R/robot/<id>/status  robot <id> -> world: its controller failed (once, then it exits)
    bso/R/world/tick         world -> observers: ground truth of the tick (poses, who got what)
    bso/R/world/status       world -> launcher: progress and the final summary
    bso/R/alive/robot/<id>   liveliness token of robot process <id>
    bso/R/alive/world        liveliness token of the world process
    bso/R/alive/recorder     liveliness token of the recorder process (world.recorder)
  world shards (docs/scaling.md), only in a run with processes.shards > 1:
    bso/R/world/shards       world (the coordinator) -> shards: tick k's control message
    bso/R/shard/<t>/from/<s> shard <s> -> shard <t>: the halo (and handovers) for tick k + 1
    bso/R/shard/<s>/report   shard <s> -> world: its robots' outboxes and what they heard
    bso/R/alive/shard/<s>    liveliness token of shard process <s>
"""

from __future__ import annotations

import re

PREFIX = "bso"
RUN_ID_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_run_id(run: str) -> str:
    if not RUN_ID_RE.match(run):
        raise ValueError(f"run id must match {RUN_ID_RE.pattern}, got {run!r}")
    return run


def robot_in(run: str, rid: int) -> str:
    return f"{PREFIX}/{run}/robot/{rid}/in"


def robot_out(run: str, rid: int) -> str:
    return f"{PREFIX}/{run}/robot/{rid}/out"


def all_robot_out(run: str) -> str:
    return f"{PREFIX}/{run}/robot/*/out"


def robot_status(run: str, rid: int) -> str:
    return f"{PREFIX}/{run}/robot/{rid}/status"


def all_robot_status(run: str) -> str:
    return f"{PREFIX}/{run}/robot/*/status"


def all_robot_in(run: str) -> str:
    return f"{PREFIX}/{run}/robot/*/in"


def world_tick(run: str) -> str:
    return f"{PREFIX}/{run}/world/tick"


def world_status(run: str) -> str:
    return f"{PREFIX}/{run}/world/status"


def alive_robot(run: str, rid: int) -> str:
    return f"{PREFIX}/{run}/alive/robot/{rid}"


def all_alive_robots(run: str) -> str:
    return f"{PREFIX}/{run}/alive/robot/*"


def alive_world(run: str) -> str:
    return f"{PREFIX}/{run}/alive/world"


def alive_recorder(run: str) -> str:
    return f"{PREFIX}/{run}/alive/recorder"


def all_alive(run: str) -> str:
    return f"{PREFIX}/{run}/alive/**"


def shard_ctl(run: str) -> str:
    return f"{PREFIX}/{run}/world/shards"


def shard_halo(run: str, to: int | str, frm: int) -> str:
    return f"{PREFIX}/{run}/shard/{to}/from/{frm}"


def shard_halos_to(run: str, to: int) -> str:
    return f"{PREFIX}/{run}/shard/{to}/from/*"


def all_shard_halos(run: str) -> str:
    return f"{PREFIX}/{run}/shard/*/from/*"


def shard_report(run: str, sid: int) -> str:
    return f"{PREFIX}/{run}/shard/{sid}/report"


def all_shard_reports(run: str) -> str:
    return f"{PREFIX}/{run}/shard/*/report"


def alive_shard(run: str, sid: int) -> str:
    return f"{PREFIX}/{run}/alive/shard/{sid}"


def all_alive_shards(run: str) -> str:
    return f"{PREFIX}/{run}/alive/shard/*"


def shard_id_of(key: str, run: str | None = None) -> int | None:
    """The <s> of bso/R/shard/<s>/... or bso/R/alive/shard/<s> (canonical digits only)."""
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != PREFIX or (run is not None and parts[1] != run):
        return None
    text = parts[3] if parts[2] == "shard" else (
        parts[4] if parts[2] == "alive" and len(parts) == 5 and parts[3] == "shard" else "")
    if not text.isdigit() or str(int(text)) != text:
        return None
    return int(text)


def robot_id_of(key: str, run: str | None = None) -> int | None:
    """The <id> of bso/R/robot/<id>/... or bso/R/alive/robot/<id> (of run R, if given), read
    at its fixed position and only in canonical form ("3", not "03"); None otherwise."""
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != PREFIX or (run is not None and parts[1] != run):
        return None
    if parts[2] == "robot":
        text = parts[3]
    elif parts[2] == "alive" and len(parts) == 5 and parts[3] == "robot":
        text = parts[4]
    else:
        return None
    if not text.isdigit() or str(int(text)) != text:
        return None
    return int(text)
