"""The studio: a local web app over one long-lived session of a graph (SPEC section 8).

``animsynth studio GRAPH.json`` shows the target mesh (coloured by each
layer's scribble, a layer's selection, blending weights, target
flexibility or stiff parts), each layer's source animation beside it
(optionally coloured by its indicator: where markers matter, the paper's
Figure 3) and the result playing in step. Painting, layers, markers and
pose edits each change the graph, re-run the session (only what is
downstream recomputes, thanks to its caches) and report which nodes
recomputed and how long they took.

The package has these parts:

- :mod:`.picking`: rays, the brush, rectangles and the camera, on plain arrays;
- :mod:`.overlays`: face labels and their colours;
- :mod:`.layers`: reading layers out of a graph and rewriting it;
- :mod:`.model`: :class:`StudioModel`, the studio without a browser, which
  the tests and the bench call;
- :mod:`.app`: :class:`StudioApp`, the viser wiring. viser is imported only
  there, so the engine does not need it.

Like the rest of ``runtime/`` this imports no geometry: node values are used
through their attributes (a mesh's ``vertices``/``faces``, an animation's
``frames``/``fps``, a partition's ``parts``/``flexibility``), port types are
compared by name, and nodes are built by type id.
"""

from animsynth.apps.studio.app import StudioApp, serve
from animsynth.apps.studio.layers import (
    LayerChain,
    layer_chain,
    private_nodes,
    result_ref,
    rewired,
    scribble_nodes,
)
from animsynth.apps.studio.model import (
    Edit,
    StudioModel,
    describe_run,
    inside_folder,
    layer_frame,
    painted,
    scribble_changes,
)
from animsynth.apps.studio.overlays import (
    OVERLAYS,
    compact,
    face_groups,
    heat_labels,
    label_colour,
    layer_labels,
    part_labels,
    relative,
)
from animsynth.apps.studio.picking import (
    View,
    brush_faces,
    face_centroids,
    nearest_corner,
    pick_face,
    quaternion_matrix,
    rectangle_faces,
    screen_turn,
    stroke_faces,
)

__all__ = [
    "StudioApp", "serve", "LayerChain", "layer_chain", "private_nodes", "result_ref", "rewired",
    "scribble_nodes", "Edit", "StudioModel", "describe_run", "inside_folder", "layer_frame",
    "painted", "scribble_changes", "OVERLAYS", "compact", "face_groups", "heat_labels",
    "label_colour", "layer_labels", "part_labels", "relative", "View", "brush_faces", "face_centroids",
    "nearest_corner", "pick_face", "quaternion_matrix", "rectangle_faces", "screen_turn", "stroke_faces",
]
