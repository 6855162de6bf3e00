"""Graphs shared by the pipeline tests."""

from __future__ import annotations

from pathlib import Path

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import Graph
from animsynth.nodes.formats import write_animation, write_mesh
from animsynth.nodes.kernels.mesh import Animation, Mesh
from animsynth.runtime import Session


def plain_transfer(folder: Path, source: Animation, target: Mesh, pairs) -> Session:
    """Sumner-style transfer of ``source`` onto ``target``: warp, correspondence, solve."""
    write_animation(folder / "source.npz", source)
    write_mesh(folder / "target.ply", target)
    g = Graph(folder)
    anim = g.add("source", "load_animation", path="source.npz")
    mesh = g.add("target", "load_mesh", path="target.ply")
    markers = g.add("markers", "load_markers", source=anim["mesh"], target=mesh, pairs=pairs)
    grads = g.add("grads", "gradients", animation=anim)
    warp = g.add("warp", "warp", source=anim["mesh"], target=mesh, markers=markers)
    corr = g.add("corr", "correspondence", source=warp["source"], target=warp["target"])
    mapped = g.add("mapped", "map_gradients", gradients=grads, correspondence=corr)
    solver = g.add("solver", "transfer_system", mesh=mesh)
    g.add("result", "transfer", system=solver, gradients=mapped)
    return Session(g, cache_dir=False)
