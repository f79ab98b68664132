"""Direct-feedthrough dependency graph and algebraic-loop detection.

Nodes are ``"component.variable"`` strings of inputs and outputs. Edges:

* connection ``a.y -> b.u`` (the source output drives the target input);
* inside one FMU, ``b.u -> b.y`` when output ``y`` depends directly on input
  ``u`` (``ModelStructure/Outputs/Unknown/@dependencies``; missing = all inputs).

A cycle in this graph is an algebraic loop: at one time instant the outputs
depend on themselves. Co-simulation breaks it with a one-step delay, but
initialization cannot, so the execution refuses it unless fixed-point
iteration is enabled.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence


@dataclass(frozen=True)
class AlgebraicLoop:
    """One strongly connected set of variables.

    Attributes
    ----------
    cycle : tuple of str
        One concrete cycle through the loop, e.g. ``("a.y", "b.u", "b.y", "a.u")``
        (the edge from the last back to the first is implied).
    components : tuple of str
        Components whose variables are in the loop, in scenario order.
    """

    cycle: tuple[str, ...]
    components: tuple[str, ...]

    def __str__(self) -> str:
        return " -> ".join(self.cycle + self.cycle[:1])


def build_graph(
    feedthrough: Mapping[str, Mapping[str, Iterable[str]]],
    connections: Iterable[tuple[str, str]],
) -> dict[str, list[str]]:
    """Adjacency lists of the dependency graph.

    Parameters
    ----------
    feedthrough : mapping
        ``{component: {output: inputs it depends on directly}}``.
    connections : iterable of (str, str)
        ``("a.y", "b.u")`` pairs, source output first.

    Returns
    -------
    dict of str to list of str
        Successors of every node, in insertion order (deterministic messages).
    """
    graph: dict[str, list[str]] = {}
    for comp, outputs in feedthrough.items():
        for out, inputs in outputs.items():
            graph.setdefault(f"{comp}.{out}", [])
            for inp in inputs:
                graph.setdefault(f"{comp}.{inp}", []).append(f"{comp}.{out}")
    for src, dst in connections:
        graph.setdefault(src, []).append(dst)
        graph.setdefault(dst, [])
    return graph


def strongly_connected(graph: Mapping[str, Sequence[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components (iterative, no recursion limit)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    result: list[list[str]] = []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(graph.get(root, ())))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, successors = work[-1]
            advanced = False
            for succ in successors:
                if succ not in index:
                    index[succ] = low[succ] = counter
                    counter += 1
                    stack.append(succ)
                    on_stack.add(succ)
                    work.append((succ, iter(graph.get(succ, ()))))
                    advanced = True
                    break
                if succ in on_stack:
                    low[node] = min(low[node], index[succ])
            if advanced:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                scc = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    scc.append(w)
                    if w == node:
                        break
                result.append(scc)
    return result


def _cycle_in(graph: Mapping[str, Sequence[str]], members: set[str], start: str) -> list[str]:
    """A shortest cycle through ``start`` staying inside ``members`` (breadth-first)."""
    parent: dict[str, str] = {}
    frontier = [start]
    seen = {start}
    while frontier:
        nxt = []
        for node in frontier:
            for succ in graph.get(node, ()):
                if succ not in members:
                    continue
                if succ == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(parent[path[-1]])
                    return path[::-1]
                if succ not in seen:
                    seen.add(succ)
                    parent[succ] = node
                    nxt.append(succ)
        frontier = nxt
    return [start]


def find_algebraic_loops(
    feedthrough: Mapping[str, Mapping[str, Iterable[str]]],
    connections: Iterable[tuple[str, str]],
    component_order: Sequence[str],
) -> list[AlgebraicLoop]:
    """All algebraic loops of a system.

    Parameters
    ----------
    feedthrough, connections
        As for :func:`build_graph`.
    component_order : sequence of str
        Scenario order, used to start each reported cycle at the first
        component's output and to order ``components``.
    outputs : iterable of str
        Unused; kept so callers can pass the output set for future filtering.

    Returns
    -------
    list of AlgebraicLoop
        Empty when the system is loop free.
    """
    graph = build_graph(feedthrough, connections)
    rank = {c: i for i, c in enumerate(component_order)}
    loops = []
    for scc in strongly_connected(graph):
        if len(scc) == 1 and scc[0] not in graph.get(scc[0], ()):
            continue
        members = set(scc)
        is_output = {n: n.split(".", 1)[1] in feedthrough.get(n.split(".", 1)[0], {}) for n in scc}
        start = min(scc, key=lambda n: (rank.get(n.split(".", 1)[0], len(rank)), not is_output[n], n))
        cycle = _cycle_in(graph, members, start)
        comps = sorted({n.split(".", 1)[0] for n in scc}, key=lambda c: rank.get(c, len(rank)))
        loops.append(AlgebraicLoop(tuple(cycle), tuple(comps)))
    loops.sort(key=lambda lp: rank.get(lp.components[0], len(rank)))
    return loops
