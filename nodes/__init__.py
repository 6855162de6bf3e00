"""The algorithm steps of the paper as node types, each module a step.

Importing this package registers every node type with the engine's catalog.
"""

# Imported for their node registrations.
from animsynth.nodes import (  # noqa: F401
    blend,
    correspondence,
    creatures,
    fields,
    gradients,
    indicator,
    interpolate,
    intersections,
    io,
    partition,
    pose,
    render,
    scribble,
    transfer,
    transform,
    warp,
)
