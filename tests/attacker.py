"""An outside process attacking a live `launcher spawn` run (tests/test_security.py).

    python tests/attacker.py MODE CONFIG RUN

CONFIG is a client config of the run (a stolen robot credential: robot 1's file from the
run-private directory, readable here because the tests run as root, the owner). Modes:

- nocreds: open a session to the run's endpoint without a login;
- wrongpw: robot 1's user name with a wrong password;
- with robot 1's valid login, once the run is ticking (world/status progress heard):
  - crossput: on every inbox of its own it hears, a well-formed spoof outbox on robot 2's key
    for that tick (full speed, claiming to lead);
  - readinbox: subscribe to robot 2's inbox and to every inbox;
  - forgedone: put a well-formed world/status "done" (robots obeyed it before access control);
  - forgetoken: declare and undeclare the liveliness token of robot 7, which does not exist
    (N = 5: the world ignores it), while a witness session with the recorder's login (the
    run has no recorder) counts the tokens it sees there;
  - admin: query the router's admin space @/**.

Prints one JSON line: {"mode", "opened", "error", "received", "sent", "replies"}.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ATTACK_S = 1.5  # how long an attack goes on once the run is ticking


def _open(mode: str, cfg_path: Path):  # type: ignore[no-untyped-def]
    import zenoh

    from wire.zsession import client_config, client_json

    base = json.loads(cfg_path.read_text())
    ep = base["connect"]["endpoints"][0]
    if mode == "nocreds":
        text = client_json(ep)
    elif mode == "wrongpw":
        text = client_json(ep, ("robot-1", "not-the-password"))
    else:
        return zenoh.open(client_config(None, cfg_path))
    tmp = cfg_path.parent.parent / f"attacker-{mode}.json5"
    tmp.write_text(text)
    try:
        return zenoh.open(client_config(None, tmp))
    finally:
        tmp.unlink()


def main(argv: list[str]) -> int:
    from launcher.badactor import spoof_outbox
    from wire import keys
    from wire.messages import decode_inbox
    from wire.status import encode_status

    mode, cfg_path, run = argv[0], Path(argv[1]), argv[2]
    rep: dict[str, object] = {"mode": mode, "opened": False, "error": None, "received": 0,
                              "sent": 0, "replies": 0}
    try:
        s = _open(mode, cfg_path)
    except Exception as exc:  # noqa: BLE001 - zenoh.ZError: the point of the test
        rep["error"] = f"{type(exc).__name__}: {str(exc)[:80]}"
        print(json.dumps(rep), flush=True)
        return 0
    rep["opened"] = True
    ticking = threading.Event()
    lock = threading.Lock()
    got = {"n": 0}
    status = s.declare_subscriber(keys.world_status(run), lambda smp: ticking.set()
                                  if b'"progress"' in smp.payload.to_bytes() else None)
    if not ticking.wait(60):
        rep["error"] = "the run never ticked"
    subs = []
    sent = 0
    if mode == "crossput":
        def on_own(smp) -> None:  # type: ignore[no-untyped-def]
            nonlocal sent
            try:
                inbox = decode_inbox(smp.payload.to_bytes(), expect_to=1)
            except ValueError:
                return
            s.put(keys.robot_out(run, 2), spoof_outbox(2, inbox["tick"], inbox["heading"],
                                                        inbox["tick"] + 1))
            with lock:
                sent += 1
        subs.append(s.declare_subscriber(keys.robot_in(run, 1), on_own))
        time.sleep(ATTACK_S)
    elif mode == "readinbox":
        def count(smp) -> None:  # type: ignore[no-untyped-def]
            with lock:
                got["n"] += 1
        subs += [s.declare_subscriber(keys.robot_in(run, 2), count),
                 s.declare_subscriber(keys.robot_in(run, 3), count),
                 s.declare_subscriber(keys.robot_out(run, 2), count)]
        time.sleep(ATTACK_S)
    elif mode == "forgedone":
        for _ in range(5):
            s.put(keys.world_status(run), encode_status("done", steps=0, interrupted=False))
            sent += 1
            time.sleep(ATTACK_S / 5)
    elif mode == "forgetoken":
        import zenoh

        from wire.zsession import client_config

        witness = zenoh.open(client_config(None, cfg_path.parent / "recorder.json5"))
        def seen(smp) -> None:  # type: ignore[no-untyped-def]
            with lock:
                got["n"] += 1
        subs.append(witness.liveliness().declare_subscriber(keys.alive_robot(run, 7), seen))
        time.sleep(0.3)
        for _ in range(5):
            tok = s.liveliness().declare_token(keys.alive_robot(run, 7))
            time.sleep(ATTACK_S / 10)
            tok.undeclare()
            sent += 1
            time.sleep(ATTACK_S / 10)
    elif mode == "admin":
        own = f"@/{s.info.zid()}/"
        for reply in s.get("@/**", timeout=2.0):
            ok = reply.ok
            if ok is not None and not str(ok.key_expr).startswith(own):
                rep["replies"] = int(rep["replies"]) + 1  # type: ignore[call-overload]
    for sub in subs:
        sub.undeclare()
    status.undeclare()
    if mode == "forgetoken":
        witness.close()
    with lock:
        rep["received"], rep["sent"] = got["n"], sent
    s.close()
    print(json.dumps(rep), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
