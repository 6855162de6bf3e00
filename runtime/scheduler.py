"""Which nodes run, in what order, and what a failure blocks: pure functions of the DAG.

Nothing here runs a node. A local executor walks :func:`execution_order`
one node at a time; a distributed backend (Dask, say) would take the same
order and :func:`upstream` map, submit each node when its upstream nodes
are done, and call the same node runner.
"""

from __future__ import annotations

from collections.abc import Iterable

import networkx as nx


def needed_nodes(dag: nx.DiGraph, targets: Iterable[str] | None = None) -> set[str]:
    """The targets and everything upstream of them; every node when targets is None."""
    if targets is None:
        return set(dag.nodes)
    needed = set()
    for target in targets:
        needed.add(target)
        needed |= nx.ancestors(dag, target)
    return needed


def execution_order(dag: nx.DiGraph, nodes: set[str]) -> list[str]:
    """A topological order of ``nodes``, breaking ties by the graph's own node order."""
    position = {node: i for i, node in enumerate(dag.nodes)}
    return list(nx.lexicographical_topological_sort(dag.subgraph(nodes),
                                                     key=position.__getitem__))


def upstream(dag: nx.DiGraph, node: str) -> list[str]:
    """The nodes whose outputs ``node`` reads."""
    return list(dag.predecessors(node))


def readers_left(dag: nx.DiGraph, nodes: set[str]) -> dict[str, int]:
    """For each of ``nodes``, how many of ``nodes`` read its outputs."""
    return {node: sum(1 for reader in dag.successors(node) if reader in nodes)
            for node in nodes}
