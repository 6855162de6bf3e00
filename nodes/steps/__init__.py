"""The node types, one module per step; importing this package registers them all."""

from animsynth.nodes.steps import (  # noqa: F401
    correspondence,
    creatures,
    fields,
    gradients,
    indicator,
    intersections,
    io,
    layers,
    partition,
    pose,
    render,
    scribble,
    transfer,
    transform,
    warp,
    weights,
)
