"""A run's bus admits only its own processes (docs/security.md): attacks by outside
processes on a real `launcher spawn` run are refused or deliver nothing, and the run's
summary is the one of the same run without them. With access control switched off
(BSO_BUS_ACL=off, the benchmark switch) the same attacks bite: the test can fail."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest
from bus import stop, wait_until
from golden_runs import normalise

from wire.access import acl_config, roster

pytestmark = pytest.mark.timeout(300)

HERE = Path(__file__).resolve().parent
ATTACKS = ["nocreds", "wrongpw", "crossput", "readinbox", "forgedone", "forgetoken", "admin"]
RUN = ("--n", "5", "--steps", "1500", "--seed", "2", "--quiet", "--no-record")


def run_dir_of(pid: int) -> Path | None:
    """The run-private directory of the launcher with this pid, once its files are there."""
    for d in Path(tempfile.gettempdir()).glob(f"bso-r{pid}*"):
        if (d / "robot-1.json5").exists() and (d / "badactor.json5").exists():
            return d
    return None


def spawn_run(out: Path, attacks: list[str], acl: bool = True, probe: Any = None,
              stop_early: bool = False) -> tuple[int, dict[str, Any], dict[str, dict[str, Any]]]:
    """A spawn run with the given attackers; `stop_early`: end it politely (SIGTERM) once the
    attackers have reported (without access control an attack can stall the run: a forged
    liveliness token makes the world wait for a robot that is not there)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **({} if acl else {"BSO_BUS_ACL": "off"})}
    launcher = subprocess.Popen([sys.executable, "-m", "launcher.cli", "spawn", *RUN, "--out",
                                 str(out)], env=env, stdin=subprocess.DEVNULL)
    procs = []
    try:
        found: list[Path] = []
        wait_until(lambda: bool(found.append(d) if (d := run_dir_of(launcher.pid)) else 0)
                   or bool(found), 60, "the run's credentials")
        rdir = found[0]
        run = rdir.name.removeprefix("bso-").split("-")[0]
        if probe is not None:
            probe(rdir, launcher.pid)
        procs = [subprocess.Popen([sys.executable, str(HERE / "attacker.py"), a,
                                   str(rdir / "robot-1.json5"), run], stdout=subprocess.PIPE,
                                  text=True) for a in attacks]
        reports = {}
        for a, p in zip(attacks, procs, strict=True):
            o, _ = p.communicate(timeout=120)
            reports[a] = json.loads(o.strip().splitlines()[-1])
        if stop_early and launcher.poll() is None:
            launcher.send_signal(signal.SIGTERM)
        rc = launcher.wait(timeout=240)
        assert not rdir.exists()  # the credentials go with the run
    finally:
        stop([*procs, launcher])
    return rc, json.loads((out / "summary.json").read_text()), reports


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    rc, s, _ = spawn_run(tmp_path_factory.mktemp("base") / "o", [])
    assert rc == 0
    return s


def test_every_attack_refused_and_the_run_unchanged(baseline: dict[str, Any],
                                                    tmp_path: Path) -> None:
    rc, s, rep = spawn_run(tmp_path / "o", ATTACKS)
    for a in ("nocreds", "wrongpw"):  # no session at all
        assert not rep[a]["opened"] and "ZError" in rep[a]["error"], rep[a]
    for a in ATTACKS[2:]:  # a stolen robot login: it connects, and it was during the run
        assert rep[a]["opened"] and rep[a]["error"] is None, rep[a]
    assert rep["crossput"]["sent"] > 10 and rep["forgedone"]["sent"] == 5
    assert rep["readinbox"]["received"] == 0  # another robot's inbox: nothing
    assert rep["forgetoken"]["sent"] == 5 and rep["forgetoken"]["received"] == 0
    assert rep["admin"]["replies"] == 0  # the router's admin space: closed
    assert rc == 0 and s["end"]["ok"]  # the forged "done" sent nobody home
    m = s["messages"]
    assert m["duplicate"] == m["invalid"] == m["late"] == m["missed"] == 0
    assert normalise(s) == normalise(baseline)
    assert not [e for e in s["liveliness_events"] if e.get("event") == "down"
                and e.get("tick", 0) < s["steps"] - 1]  # no forged token came and went


def test_without_access_control_the_attacks_bite(tmp_path: Path) -> None:
    """(A forged "done" bites too, sending every robot home: tests/test_faults.py showed it
    before access control; it would end this run before the others show.)"""
    _, s, rep = spawn_run(tmp_path / "o", ["crossput", "readinbox", "forgetoken", "admin"],
                          acl=False, stop_early=True)
    assert rep["readinbox"]["received"] > 0 and rep["admin"]["replies"] > 0
    m = s["messages"]
    assert m["duplicate"] + m["late"] > 0  # the spoofed outboxes reached the world
    assert rep["forgetoken"]["received"] == 10  # 5 forged tokens, each up and down


def test_credentials_are_private_and_never_on_a_command_line(tmp_path: Path) -> None:
    def probe(rdir: Path, pid: int) -> None:
        assert stat.S_IMODE(rdir.stat().st_mode) == 0o700
        secrets = []
        for f in rdir.iterdir():
            assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
        for line in (rdir / "users.txt").read_text().splitlines():
            secrets.append(line.split(":", 1)[1])
        assert len(secrets) == len(roster(5))
        wait_until(lambda: len(children(pid)) >= 7, 60, "the run's processes")
        for child in children(pid):
            for part in ("cmdline", "environ"):
                try:
                    text = Path(f"/proc/{child}/{part}").read_bytes().decode(errors="replace")
                except OSError:
                    continue
                assert not any(pw in text for pw in secrets), (child, part)

    rc, _, _ = spawn_run(tmp_path / "o", [], probe=probe)
    assert rc == 0


def children(pid: int) -> list[int]:
    """Every descendant of `pid` (robots are grandchildren, via the zygote)."""
    parent = {}
    for st in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent[int(st.parent.name)] = int(st.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out += kids
        todo += kids
    return out


def test_acl_is_default_deny_and_names_every_identity() -> None:
    acl = acl_config("R", roster(3))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert {s["usernames"][0] for s in acl["subjects"]} == set(roster(3))
    robot1 = [r for r in acl["rules"] if r["id"].startswith("robot-1-")]
    puts = [k for r in robot1 if r["flows"] == ["ingress"] and "put" in r["messages"]
            for k in r["key_exprs"]]
    assert puts == ["bso/R/robot/1/out", "bso/R/robot/1/status"]  # its own keys only
    assert not any("@" in k for r in acl["rules"] for k in r["key_exprs"])


@pytest.mark.parametrize(("argv", "says"), [
    (["router", "--listen", "tcp/10.1.2.3:7447"], "--insecure"),
    (["router", "--listen", "tls/10.1.2.3:7447"], "tls needs --pki"),
    (["robots", "--run", "r", "--connect", "tcp/10.1.2.3:7447", "--spec", "x.json",
      "--ids", "0"], "--insecure"),
    (["world", "--run", "r", "--connect", "tls/10.1.2.3:7447", "--pki", "nowhere", "--n",
      "3"], "nowhere/ca.pem is missing"),
    (["router", "--listen", "tls/10.1.2.3:7447", "--pki", "p"], "--pki needs --name"),
    (["pki", "PKIDIR", "--n", "3", "--host", "nope"], "--host must look like NAME=ADDR"),
])
def test_transport_options_are_checked(argv: list[str], says: str, tmp_path: Path) -> None:
    argv = [a.replace("PKIDIR", str(tmp_path / "pki")) for a in argv]
    p = subprocess.run([sys.executable, "-m", "launcher.cli", *argv, *(
        ["--out", str(tmp_path / "o")] if argv[0] == "world" else [])], capture_output=True,
        text=True, timeout=60, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(HERE.parent)})
    assert p.returncode == 2 and says in p.stderr and len(p.stderr.strip().splitlines()) == 1, \
        p.stderr


def test_pki_makes_private_keys_and_refuses_to_overwrite(tmp_path: Path) -> None:
    pki = tmp_path / "pki"
    cmd = [sys.executable, "-m", "launcher.cli", "pki", str(pki), "--n", "2", "--host",
           "a=10.0.0.1"]
    assert subprocess.run(cmd, capture_output=True, timeout=60).returncode == 0
    names = sorted(p.name for p in pki.iterdir())
    assert names == sorted(["ca.pem", "ca.key", *(f"{w}.{e}" for w in ["router-a",
                            *roster(2)] for e in ("pem", "key"))])
    assert all(stat.S_IMODE((pki / n).stat().st_mode) == 0o600 for n in names
               if n.endswith(".key"))
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "already holds a PKI" in again.stderr


def test_credentials_of_a_sigkilled_launcher_are_swept(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from launcher.busauth import RunCredentials

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f"bso-rX-p{dead.pid}-abc"
    stale.mkdir(mode=0o700)
    (stale / "users.txt").write_text("robot-0:old\n")
    mine = RunCredentials("rY", 2)  # this process is alive: its own directory stays
    try:
        assert not stale.exists() and mine.dir.exists()
        assert f"-p{os.getpid()}-" in mine.dir.name
    finally:
        mine.close()
    assert not mine.dir.exists()
