"""The algorithm steps of the paper as node types, each module a step.

Importing this package registers every node type with the engine's catalog.
"""

from animsynth.graph.errors import treat_as_input_error
from animsynth.nodes.errors import InvalidInput

treat_as_input_error(InvalidInput)

# Imported for their node registrations.
from animsynth.nodes import (  # noqa: E402,F401
    blend,
    correspondence,
    creatures,
    fields,
    gradients,
    indicator,
    interpolate,
    io,
    partition,
    pose,
    render,
    scribble,
    transfer,
    transform,
    warp,
)
