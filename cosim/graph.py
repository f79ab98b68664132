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

import graphlib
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
    """Strongly connected components (``scipy.sparse.csgraph``), each in node insertion order."""
    import numpy as np
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    nodes = list(graph)
    for succs in graph.values():
        nodes.extend(s for s in succs if s not in graph)
    index = {n: i for i, n in enumerate(dict.fromkeys(nodes))}
    rows = [index[a] for a, succs in graph.items() for _ in succs]
    cols = [index[b] for succs in graph.values() for b in succs]
    n = len(index)
    if n == 0:
        return []
    matrix = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, labels = connected_components(matrix, directed=True, connection="strong")
    groups: dict[int, list[str]] = {}
    for node, i in index.items():
        groups.setdefault(int(labels[i]), []).append(node)
    return list(groups.values())


def has_cycle(graph: Mapping[str, Sequence[str]]) -> bool:
    """Whether the graph (successor lists) has a cycle, a node that is its own successor included."""
    try:
        graphlib.TopologicalSorter(graph).prepare()  # successors as predecessors: the same cycles
    except graphlib.CycleError:
        return True
    return False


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

    Returns
    -------
    list of AlgebraicLoop
        Empty when the system is loop free.
    """
    graph = build_graph(feedthrough, connections)
    if not has_cycle(graph):  # the common case, without importing scipy (~0.2 s of run's start)
        return []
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
