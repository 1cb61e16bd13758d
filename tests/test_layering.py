"""The package layering of docs/architecture.md, enforced on every import statement:

    model  <-  wire  <-  agents, world  <-  launcher

A package imports only from the layers below it (and itself); agents and world never import
each other; the pure modules (everything but the process adapters) import neither zenoh nor
rerun, so robot logic, the world's logic and the maths stay testable without a bus."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("model", "wire", "agents", "world", "launcher")
ALLOWED = {
    "model": {"model"},
    "wire": {"model", "wire"},
    "agents": {"model", "wire", "agents"},
    "world": {"model", "wire", "world"},
    "launcher": set(OURS),
}
# process adapters: the only modules that may touch the bus or the recording library
ADAPTERS = {"wire/zsession.py", "agents/node.py", "agents/zygote.py", "world/node.py",
            "world/shard.py",
            "world/recorder.py", "world/recording.py", "launcher/spawn.py", "launcher/cli.py",
            "launcher/badactor.py", "launcher/faultctl.py", "launcher/engine.py"}
IO_LIBS = ("zenoh", "rerun")


def imports(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, node.lineno))
    return out


def modules() -> list[Path]:
    return sorted(p for pkg in OURS for p in (ROOT / pkg).glob("*.py"))


def violations(path: Path, root: Path = ROOT) -> list[str]:
    """Every import of `path` that breaks the layers, one line each."""
    pkg = path.parent.name
    rel = str(path.relative_to(root))
    out = []
    for name, line in imports(path):
        top = name.split(".")[0]
        if top in OURS and top not in ALLOWED[pkg]:
            out.append(f"{rel}:{line} imports {name}: {pkg} may import only "
                       f"{sorted(ALLOWED[pkg])}")
        if top in IO_LIBS and rel not in ADAPTERS:
            out.append(f"{rel}:{line} imports {top}, but it is not an adapter")
    return out


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_follow_the_layers(path: Path) -> None:
    assert not violations(path)


def test_the_test_can_fail(tmp_path: Path) -> None:
    bad = tmp_path / "agents" / "x.py"
    bad.parent.mkdir()
    bad.write_text("from world.world import World\nimport zenoh\n")
    found = violations(bad, tmp_path)
    assert len(found) == 2 and "imports world.world" in found[0] and "zenoh" in found[1]
