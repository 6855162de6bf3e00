"""The algorithm steps of the paper as node types, each module a step.

Importing this package registers every node type with the engine's catalog.
"""

from animsynth.nodes.errors import InvalidInput
from animsynth.graph.errors import treat_as_input_error

treat_as_input_error(InvalidInput)

from animsynth.nodes import io  # noqa: E402,F401  (registers the node types)
