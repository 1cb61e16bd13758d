"""Per-run credentials of `launcher spawn` (docs/security.md).

Fresh for every run: a random password per process identity (wire/access.py roster), kept
in a run-private directory (mode 0700, under $TMPDIR) as files of mode 0600: the router's
`user:password` dictionary, the router's config (router.json5: the dictionary's path and the
ACL, opened by the world process, which is the run's router) and one Zenoh client config per
identity, whose PATH a child gets
as `--zenoh-config` (a password never appears on a command line or in an environment, both
readable in /proc). The directory is removed when the run ends; one left by a launcher
that was SIGKILLed (its passwords dead with its router) is removed by the next run.
"""

from __future__ import annotations

import os
import secrets
import shutil
import tempfile
from pathlib import Path
from typing import Any

from wire.access import roster
from wire.zsession import RouterSecurity, client_json, router_json, write_private

PASSWORD_BYTES = 24  # 192 bits, url-safe text (no ':', which separates user and password)


class RunCredentials:
    def __init__(self, run: str, n: int, shards: int = 1) -> None:
        sweep_stale()
        self.dir = Path(tempfile.mkdtemp(prefix=f"bso-{run}-p{os.getpid()}-"))  # mode 0700
        self.passwords = {who: secrets.token_urlsafe(PASSWORD_BYTES) for who in roster(n, shards)}
        self.users_file = write_private(self.dir / "users.txt", "".join(
            f"{who}:{pw}\n" for who, pw in self.passwords.items()))
        self.files: dict[str, Path] = {}

    def write_clients(self, endpoint: str) -> None:
        """One client config per identity, towards the router at `endpoint`."""
        for who, pw in self.passwords.items():
            self.files[who] = write_private(self.dir / f"{who}.json5",
                                            client_json(endpoint, (who, pw)))

    def router_file(self, acl: dict[str, Any] | None, listen: str = "tcp/127.0.0.1:0") -> Path:
        """The run's router config (its logins and ACL), for the world process to open as
        the router (`launcher spawn`, docs/security.md)."""
        return write_private(self.dir / "router.json5", router_json(
            listen, security=RouterSecurity(users_file=self.users_file, acl=acl)))

    def client_file(self, who: str) -> Path:
        return self.files[who]

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def sweep_stale() -> None:
    """Remove the credential directories of our launchers that are gone (SIGKILLed)."""
    for d in Path(tempfile.gettempdir()).glob("bso-*-p*-*"):
        try:
            pid = int(d.name.split("-p", 1)[1].split("-", 1)[0])
            if d.stat().st_uid != os.getuid() or Path(f"/proc/{pid}").exists():
                continue
        except (ValueError, IndexError, OSError):
            continue
        shutil.rmtree(d, ignore_errors=True)
