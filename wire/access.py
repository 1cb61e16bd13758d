"""Who may do what on a run's bus: the identities of a run and the router's access control.

A run's roster is its identities: `world`, `recorder`, `robot-<i>` for each robot id,
`badactor` (the bad-actor fault: robot-like, no robot of its own) and `launcher` (the
supervisor of `launcher spawn`, which follows the world's status); across hosts, each host's
router `router-<host>` too (launcher/pki.py). In `launcher spawn` the run's router is the
world process itself (or, `--bus-router launcher`, the launcher): the router's own session is
local, needs no login and is not filtered. Each gets its own
credentials (usrpwd, or a TLS certificate whose common name is the identity) and the rights
below, nothing else: Zenoh `access_control`, default deny, ingress (what it may send) and
egress (what the router may hand it). docs/security.md explains the table.

| identity | may put | may subscribe | liveliness token | liveliness subscribe |
|---|---|---|---|---|
| robot-i | robot/i/out, robot/i/status | robot/i/in, world/status | alive/robot/i | - |
| world | robot/*/in, world/tick, world/status | robot/*/out, | alive/world | alive/robot/*, |
|  |  | robot/*/status |  | alive/recorder |
| recorder | - | world/tick, world/status | alive/recorder | alive/** |
| badactor | - | world/status | - | - |
| launcher | - | world/status | - | - |
| shard-s | robot/*/in, shard/*/from/s, | robot/*/out, world/shards, | alive/shard/s | |
|  | shard/s/report | shard/s/from/*, world/status |  | alive/robot/*, alive/world |
| world, shards > 1 | + world/shards | + shard/*/report | | + alive/shard/* |
| router-<host> | everything under bso/R/**, both ways (router to router) | | | |

Pure: dictionaries in, dictionaries out (wire/zsession.py puts them in a zenoh.Config).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from wire import keys

WORLD, RECORDER, BADACTOR, LAUNCHER = "world", "recorder", "badactor", "launcher"
ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]


def robot_user(rid: int) -> str:
    return f"robot-{rid}"


def shard_user(sid: int) -> str:
    return f"shard-{sid}"


def roster(n: int, shards: int = 1) -> list[str]:
    """Every process identity of a run of n robots (routers apart); with world shards
    (shards > 1) one identity per shard too."""
    return [WORLD, RECORDER, BADACTOR, LAUNCHER, *(robot_user(i) for i in range(n)),
            *(shard_user(s) for s in range(shards if shards > 1 else 0))]


@dataclass(frozen=True)
class Rights:
    """Key expressions one identity may use, by message kind (ingress: it sends)."""

    put: tuple[str, ...] = ()
    put_match: tuple[str, ...] = ()  # the subscriptions its puts go to (egress declarations)
    sub: tuple[str, ...] = ()
    token: tuple[str, ...] = ()
    alive_sub: tuple[str, ...] = ()


def rights(run: str, who: str, shards: int = 1) -> Rights:
    """The rights of identity `who` in run `run` (the table of the module docstring);
    `shards` > 1: a run with world shards (the world coordinates them)."""
    if who.startswith("shard-"):
        s = int(who.removeprefix("shard-"))
        return Rights(put=(keys.all_robot_in(run), keys.shard_halo(run, "*", s),
                           keys.shard_report(run, s)),
                      put_match=(keys.all_robot_in(run), keys.all_shard_halos(run),
                                 keys.all_shard_reports(run)),
                      sub=(keys.all_robot_out(run), keys.shard_ctl(run),
                           keys.shard_halos_to(run, s), keys.world_status(run)),
                      token=(keys.alive_shard(run, s),),
                      alive_sub=(keys.all_alive_robots(run), keys.alive_world(run)))
    if who == WORLD and shards > 1:
        base = rights(run, who)
        return Rights(put=(*base.put, keys.shard_ctl(run)), put_match=(
            *base.put, keys.shard_ctl(run)), sub=(*base.sub, keys.all_shard_reports(run)),
            token=base.token, alive_sub=(*base.alive_sub, keys.all_alive_shards(run)))
    if who.startswith("robot-"):
        i = int(who.removeprefix("robot-"))
        return Rights(put=(keys.robot_out(run, i), keys.robot_status(run, i)),
                      put_match=(keys.all_robot_out(run), keys.all_robot_status(run)),
                      sub=(keys.robot_in(run, i), keys.world_status(run)),
                      token=(keys.alive_robot(run, i),))
    if who == WORLD:
        return Rights(put=(keys.all_robot_in(run), keys.world_tick(run), keys.world_status(run)),
                      sub=(keys.all_robot_out(run), keys.all_robot_status(run)),
                      token=(keys.alive_world(run),),
                      alive_sub=(keys.all_alive_robots(run), keys.alive_recorder(run)))
    if who == RECORDER:
        return Rights(sub=(keys.world_tick(run), keys.world_status(run)),
                      token=(keys.alive_recorder(run),), alive_sub=(keys.all_alive(run),))
    if who in (BADACTOR, LAUNCHER):
        return Rights(sub=(keys.world_status(run),))
    raise ValueError(f"no such identity {who!r}")


def _rules(rid: str, r: Rights) -> list[dict[str, Any]]:
    """Zenoh ACL rules for one identity's rights. Sending a put needs ingress put; receiving
    one needs egress put on the subscribed keys; a subscription or liveliness subscription
    needs its declaration in (ingress) and the matching declarations out (egress: the
    router tells a liveliness subscriber which tokens exist, and a publisher which
    subscriptions match, or its puts stay local: `put_match`, a key including the
    subscriber's, such as the world's bso/R/robot/*/out for a robot's outbox)."""
    out = []

    def rule(tag: str, messages: list[str], flows: list[str], exprs: tuple[str, ...]) -> None:
        if exprs:
            out.append({"id": f"{rid}-{tag}", "messages": messages, "flows": flows,
                        "permission": "allow", "key_exprs": list(exprs)})

    rule("put", ["put"], ["ingress"], r.put)
    rule("put-match", ["declare_subscriber"], ["egress"], r.put_match or r.put)
    rule("sub", ["declare_subscriber"], ["ingress"], r.sub)
    rule("recv", ["put"], ["egress"], r.sub)
    rule("token", ["liveliness_token"], ["ingress"], r.token)
    rule("alive-sub", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"],
         r.alive_sub)
    rule("alive-recv", ["liveliness_token"], ["egress"], r.alive_sub)
    return out


def acl_config(run: str, identities: list[str], routers: list[str] | tuple[str, ...] = (), *,
               by: str = "usernames", shards: int = 1) -> dict[str, Any]:
    """The router's `access_control` for run `run`: default deny; each identity (subject
    matched `by` "usernames" or "cert_common_names") gets exactly its rights; `routers`
    (the other hosts' routers) may carry everything of the run, both ways, and nothing of
    the admin space."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for who in [*identities, *routers]:
        sid = f"s-{who}"
        subjects.append({"id": sid, by: [who]})
        if who in routers:
            mine = [{"id": f"{who}-all", "messages": ALL_MESSAGES,
                     "flows": ["ingress", "egress"], "permission": "allow",
                     "key_exprs": [f"{keys.PREFIX}/{run}/**"]}]
        else:
            mine = _rules(who, rights(run, who, shards))
        rules += mine
        policies.append({"rules": [r["id"] for r in mine], "subjects": [sid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}
