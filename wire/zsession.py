"""Opening Zenoh sessions the way every bso-swarm process does (the only zenoh config code).

Scouting (multicast and gossip) is always off, so two runs on one machine never meet and a
client only ever talks to the endpoint it was given. Shared memory is off so the receive-size
limit applies to every message. A run's bus admits only its own processes
(docs/security.md): the router takes a usrpwd dictionary, an access-control table
(wire/access.py) and, across hosts, mutual TLS (`RouterSecurity`); a client finds its
credentials in its private Zenoh config file (`client_json`, passed by path as
`--zenoh-config`, never on a command line).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

RX_MAX_MESSAGE_BYTES = 1 << 20  # zenoh link limit (our own decoder enforces 256 KiB)
LEASE_MS = 2000  # liveliness of a stopped (SIGSTOP) process expires after ~2 s


def _common(cfg: Any) -> None:
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    cfg.insert_json5("transport/shared_memory/enabled", "false")
    cfg.insert_json5("transport/link/rx/max_message_size", str(RX_MAX_MESSAGE_BYTES))
    cfg.insert_json5("transport/link/tx/lease", str(LEASE_MS))


@dataclass(frozen=True)
class TlsFiles:
    """PEM files of one TLS identity (launcher/pki.py): the run's CA, a certificate whose
    common name is the identity (wire/access.py), its private key."""

    ca: Path
    cert: Path
    key: Path

    def config(self) -> dict[str, Any]:
        """transport/link/tls: verify the peer against the CA, show our certificate both
        when listening and when connecting (mutual TLS: the router reads the client's CN)."""
        return {"root_ca_certificate": str(self.ca), "enable_mtls": True,
                "listen_certificate": str(self.cert), "listen_private_key": str(self.key),
                "connect_certificate": str(self.cert), "connect_private_key": str(self.key),
                "verify_name_on_connect": True}


@dataclass(frozen=True)
class RouterSecurity:
    """What a run's router enforces: usrpwd logins (a `user:password` file), the ACL
    (wire/access.acl_config; None: off) and mutual TLS (None: plain tcp)."""

    users_file: Path | None = None
    acl: dict[str, Any] | None = None
    tls: TlsFiles | None = None


def router_json(listen: str = "tcp/127.0.0.1:0", connect: Sequence[str] = (),
                security: RouterSecurity | None = None) -> str:
    """The Zenoh config of a router listening on `listen`; with `connect`, meshed with the
    routers there (router to router, Zenoh's own link-state routing: docs/protocol.md). As a
    file (`write_private`: it names the password file and holds the ACL), a process opens it
    as a router by path (--zenoh-config): the world of `launcher spawn` is the run's router."""
    sec = security or RouterSecurity()
    cfg: dict[str, Any] = {"mode": "router", "listen": {"endpoints": [listen]},
                           "connect": {"endpoints": list(connect)},
                           "adminspace": {"enabled": True}}  # to read back the port bound
    transport: dict[str, Any] = {}
    if sec.users_file is not None:
        transport["auth"] = {"usrpwd": {"dictionary_file": str(sec.users_file)}}
    if sec.tls is not None:
        transport["link"] = {"tls": sec.tls.config()}
    if transport:
        cfg["transport"] = transport
    if sec.acl is not None:
        cfg["access_control"] = sec.acl
    return json.dumps(cfg, indent=1) + "\n"


def router_config(listen: str = "tcp/127.0.0.1:0", connect: Sequence[str] = (),
                  security: RouterSecurity | None = None) -> Any:
    """A router's zenoh.Config (`router_json`), opened in this process."""
    import zenoh

    cfg = zenoh.Config.from_json5(router_json(listen, connect, security))
    _common(cfg)
    return cfg


def client_json(connect: str, login: tuple[str, str] | None = None,
                tls: TlsFiles | None = None) -> str:
    """The Zenoh config file of one client of a run: its endpoint, its usrpwd login and/or
    its TLS identity. Write it with `write_private`; pass its path as --zenoh-config."""
    cfg: dict[str, Any] = {"mode": "client", "connect": {"endpoints": [connect]},
                           "listen": {"endpoints": []}}
    transport: dict[str, Any] = {}
    if login is not None:
        transport["auth"] = {"usrpwd": {"user": login[0], "password": login[1]}}
    if tls is not None:
        transport["link"] = {"tls": tls.config()}
    if transport:
        cfg["transport"] = transport
    return json.dumps(cfg, indent=1) + "\n"


def write_private(path: Path, text: str) -> Path:
    """Write a secret file readable by its owner only (mode 0600, created new: an existing
    file, perhaps planted by someone else, is an error)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return path


def client_config(connect: str | None = None, config_file: Path | None = None) -> Any:
    """Client mode towards `connect` (tcp/HOST:PORT), or a Zenoh config file (a client's,
    or a router's: `router_json`)."""
    import zenoh

    if config_file is not None:
        cfg = zenoh.Config.from_file(str(config_file))
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps([connect]))
        cfg.insert_json5("listen/endpoints", "[]")
    _common(cfg)
    return cfg


def bound_endpoint(session: Any) -> str:
    """The tcp endpoint a router session listens on (port 0 resolved), via its admin space."""
    for reply in session.get(f"@/{session.info.zid()}/router", timeout=2.0):
        if reply.ok is not None:
            locs = json.loads(reply.ok.payload.to_bytes())["locators"]
            for loc in locs:
                if loc.startswith("tcp/"):
                    return str(loc)
    raise RuntimeError("the router reports no tcp endpoint")


def add_bus_arguments(p: Any) -> None:
    """The options every bso-swarm process takes to find its bus (argparse parser `p`)."""
    p.add_argument("--run", required=True)
    p.add_argument("--connect", default=None, help="router endpoint, tcp/HOST:PORT")
    p.add_argument("--zenoh-config", type=Path, default=None)
    p.add_argument("--parent-pid", type=int, default=None)


def check_bus_arguments(p: Any, args: Any) -> None:
    if (args.connect is None) == (args.zenoh_config is None):
        p.error("give exactly one of --connect and --zenoh-config")


def add_spec_argument(p: Any) -> None:
    """--spec FILE: the run spec (model/spec.py), the whole description of the run."""
    p.add_argument("--spec", type=Path, required=True,
                   help="the run's spec.json (launcher writes it; model/spec.py)")


def load_spec(p: Any, path: Path) -> Any:
    """The checked RunSpec at `path`, or one line on stderr and exit 2 (argparse `p`)."""
    from model.spec import RunSpec, SpecError

    try:
        return RunSpec.load(path)
    except SpecError as exc:
        p.error(str(exc))


ONE_THREAD_RUNTIME = ("(rx: (handover: app), tx: (handover: app), net: (handover: app), "
                      "acc: (handover: app))")
"""Zenoh's runtimes (receive, transmit, network, accept) all on its one `app` worker thread:
by default a process runs five tokio threads (rx has two), and a message in and one out
wake three of them. A robot gets one inbox and sends one outbox per tick, so the extra
threads buy it no parallelism, only wake-ups (docs/performance.md)."""


def lean_runtime() -> None:
    """Use ONE_THREAD_RUNTIME in this process unless ZENOH_RUNTIME says otherwise. Call it
    before the first session opens (Zenoh reads the variable once, at its first use)."""
    os.environ.setdefault("ZENOH_RUNTIME", ONE_THREAD_RUNTIME)


def open_session(cfg: Any) -> Any:
    import zenoh

    return zenoh.open(cfg)
