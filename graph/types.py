"""Port types: the names that say what flows along an edge.

A port type is a name and a one-line doc, nothing more: the engine checks
that connected ports carry the same type (or that one of them is ``Any``)
when a graph is built or validated, never at run time, and it never looks
inside the values. What the values are is the business of the nodes: the domain's port
types (Mesh, Animation, ...) are declared with them, in
:mod:`animsynth.nodes.types`; only the generic ones are here.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PortType:
    """The type of a node port, compared by name."""

    name: str
    doc: str = ""

    def accepts(self, other: PortType) -> bool:
        """Whether an output of type ``other`` may feed an input of this type."""
        return self.name == other.name or "Any" in (self.name, other.name)

    def __str__(self) -> str:
        return self.name


Any = PortType("Any", "any value; connects to every port type")
Number = PortType("Number", "a scalar or an array of numbers")
File = PortType("File", "a path to a file a node wrote")
