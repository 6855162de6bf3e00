"""The port types of the domain: what flows between the paper's steps.

A port type is only a name the engine compares when a graph is built (see
:mod:`animsynth.graph.types`); the values themselves are the kernels' classes
(:class:`~animsynth.nodes.kernels.mesh.Mesh`, ...). The generic types ``Any``,
``Number`` and ``File`` are the engine's and are re-exported here so that a
step needs one import.
"""

from animsynth.graph.types import Any, File, Number, PortType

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

__all__ = [
    "Any", "File", "Number", "PortType", "Mesh", "Animation", "Markers", "FaceField",
    "Correspondence", "Partition", "Scribble", "Selection", "Weights", "Gradients", "Rotations",
    "Landmarks", "Solver", "Image",
]
