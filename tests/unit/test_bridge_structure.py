"""The shape of bridge/: no import cycle among its modules (every import counts, lazy and
typing-only ones too), one PX4 mode codec."""

from __future__ import annotations

import ast
from pathlib import Path

BRIDGE = Path(__file__).resolve().parents[2] / "bridge"


def import_graph(root: Path) -> dict[str, set[str]]:
    """``bridge.x`` -> the ``bridge.*`` modules it imports anywhere in its source."""
    graph: dict[str, set[str]] = {}
    for f in sorted(root.glob("*.py")):
        deps: set[str] = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                if node.module == "bridge":
                    deps |= {f"bridge.{a.name}" for a in node.names}
                elif node.module.startswith("bridge."):
                    deps.add(node.module)
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.startswith("bridge.")}
        graph[f"bridge.{f.stem}"] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module, or a self-import."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                found.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle() -> None:
    g = {"bridge.a": {"bridge.b"}, "bridge.b": {"bridge.c"}, "bridge.c": {"bridge.a"},
         "bridge.d": {"bridge.a"}}
    assert cycles(g) == [["bridge.a", "bridge.b", "bridge.c"]]


def test_bridge_has_no_import_cycle() -> None:
    graph = import_graph(BRIDGE)
    assert graph.get("bridge.vehicle")
    assert cycles(graph) == []


def test_topics_and_codec_sit_at_the_bottom() -> None:
    """The typed messages and the mode codec import no owner."""
    graph = import_graph(BRIDGE)
    assert graph["bridge.modes"] == set()
    assert graph["bridge.topics"] <= {"bridge.geo", "bridge.modes"}


def test_one_px4_mode_codec() -> None:
    from bridge import modenames, modes
    from tools.fly.px4 import Px4Mode
    assert modenames.px4_mode_name is modes.px4_mode_name
    assert modes.encode(4, 3) == (4 << 16) | (3 << 24) == modes.px4_custom_mode("AUTO.LOITER")
    for m in Px4Mode:                         # the GCS side agrees with the vehicle side
        assert modes.decode(m.custom_mode) == (int(m.value[0]), int(m.value[1]))
        fm = modes.decode_custom_mode(m.custom_mode)
        assert fm is None or fm.custom_mode == m.custom_mode
