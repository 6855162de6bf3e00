"""Port types: the names that say what flows along an edge.

A port type is a name and a one-line doc, nothing more: the engine checks
that connected ports carry the same type (or that one of them is ``Any``)
when a graph is built or validated, never at run time, and it never looks
inside the values. What the values are is the business of the nodes.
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
Mesh = PortType("Mesh", "a triangle mesh: vertices (n, 3), faces (m, 3)")
Animation = PortType("Animation", "a reference mesh plus k frames of vertex positions and an fps")
Markers = PortType("Markers", "corresponding vertex pairs (p, 2): source vertex, target vertex")
FaceField = PortType("FaceField", "one scalar per face (m,)")
Correspondence = PortType("Correspondence", "target face -> compatible source faces (sparse)")
Partition = PortType("Partition", "a part id per face and which parts are stiff")
Scribble = PortType("Scribble", "a raw user selection on a mesh: faces, vertices, spheres, strokes")
Selection = PortType("Selection", "a boolean per face")
Weights = PortType("Weights", "a blending weight per face in [0, 1]")
Gradients = PortType("Gradients", "per-frame, per-face deformation gradients with their polar parts")
Rotations = PortType("Rotations", "a rotation per face (pose edits)")
Landmarks = PortType("Landmarks", "named points on a mesh: landmark name -> vertex index")
Solver = PortType("Solver", "a factorized linear system, reused across right-hand sides")
Image = PortType("Image", "a rendered picture or animation file")
File = PortType("File", "a path to a file a node wrote")
Number = PortType("Number", "a scalar or an array of numbers")

BUILTIN = {
    t.name: t
    for t in (
        Any, Mesh, Animation, Markers, FaceField, Correspondence, Partition, Scribble,
        Selection, Weights, Gradients, Rotations, Landmarks, Solver, Image, File, Number,
    )
}
