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

- :mod:`.overlays`: face labels and their colours;
- :mod:`.layers`: reading layers out of a graph and rewriting it;
- :mod:`.history`: the edits that can be undone and redone;
- :mod:`.playback`: animations held in the browser, each frame sent once;
- :mod:`.model`: :class:`StudioModel`, the studio without a browser, which
  the tests and the bench call;
- :mod:`.app`: :class:`StudioApp`, the viser wiring. viser is imported only
  there, so the engine does not need it.

The studio is an application on top of the engine and the nodes: it writes
no geometry of its own. Rays, the brush and rectangles are the kernels of
:mod:`animsynth.nodes.kernels.picking`, the browser's camera a
:class:`animsynth.nodes.kernels.camera.Camera`, a source's frame on screen
the layer nodes' timing (:func:`animsynth.nodes.kernels.layering.layer_times`),
and the nodes it adds are named by the type ids and built by the chains of
:mod:`animsynth.nodes.recipes`. It never imports ``animsynth.nodes.steps``:
node values are used through their attributes (a mesh's
``vertices``/``faces``, a partition's ``parts``/``flexibility``) and port
types are compared by name.
"""

from animsynth.apps.studio.app import StudioApp, serve
from animsynth.apps.studio.history import History, Step
from animsynth.apps.studio.layers import (
    LayerChain,
    layer_chain,
    private_nodes,
    result_ref,
    rewired,
    scribble_nodes,
    target_mesh_ref,
    warp_between,
)
from animsynth.apps.studio.model import (
    Edit,
    StudioModel,
    describe_edit,
    describe_run,
    inside_folder,
    painted,
    scribble_changes,
    selection_notes,
)
from animsynth.apps.studio.overlays import (
    OVERLAYS,
    Legend,
    compact,
    face_groups,
    heat_labels,
    heat_top,
    label_colour,
    layer_colours,
    layer_labels,
    legend_html,
    part_labels,
    relative,
)

__all__ = [
    "StudioApp", "serve", "History", "Step", "LayerChain", "layer_chain", "private_nodes",
    "result_ref", "rewired", "scribble_nodes", "target_mesh_ref", "warp_between", "Edit",
    "StudioModel", "describe_edit", "describe_run", "inside_folder", "painted",
    "scribble_changes", "selection_notes", "OVERLAYS", "Legend", "compact", "face_groups",
    "heat_labels", "heat_top", "label_colour", "layer_colours", "layer_labels", "legend_html",
    "part_labels", "relative",
]
