"""Colouring meshes by face: labels per face, a colour per label, one sub-mesh per label.

viser's simple meshes take one colour each, so a coloured mesh is drawn as
one sub-mesh per label. Each sub-mesh carries only the vertices its faces
use (:func:`compact`), so that playing an animation sends each vertex about
once a frame however many colours there are.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

# Tab10-like colours, distinct on a grey mesh; a layer keeps one (see layer_colours).
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207)]
BASE_COLOUR = (190, 190, 190)
HEAT_BINS = 8
# What the target can be coloured by: each layer's scribble in its colour, the
# chosen layer's selection, blending weights, target flexibility (the partition's
# indicator) and stiff parts; or nothing.
OVERLAYS = ("scribbles", "selection", "weights", "indicator", "partitions", "none")
HEAT_OVERLAYS = ("weights", "indicator")


def layer_labels(n_faces: int, masks: Sequence[np.ndarray],
                 ids: Sequence[int] | None = None) -> np.ndarray:
    """A layer's label per face (its colour, :func:`layer_colours`), -1 where no mask
    marks it; later layers win overlaps, as later layers are blended over earlier ones.

    Parameters
    ----------
    n_faces : int, m
    masks : (m,) bool arrays, one per layer, in layer order
    ids : the label of each layer; by default its index

    Returns
    -------
    (m,) int64 array
    """
    labels = np.full(n_faces, -1, dtype=np.int64)
    for index, mask in enumerate(masks):
        labels[np.asarray(mask, dtype=bool)] = index if ids is None else ids[index]
    return labels


def layer_colours(layers: Sequence[str], remembered: Mapping[str, int]) -> dict[str, int]:
    """A palette index per layer that stays the layer's for as long as it exists.

    A layer keeps the index it was given before (``remembered``, which may
    name layers that are gone: an undone removal brings a layer back in its
    colour); a new layer, or one whose index another layer now holds, takes
    the smallest index no layer holds. Removing a layer so recolours no other.

    Parameters
    ----------
    layers : the layers' names, in layer order
    remembered : name -> palette index, from before

    Returns
    -------
    dict from each of ``layers`` to its palette index
    """
    colours: dict[str, int] = {}
    for layer in layers:
        index = remembered.get(layer)
        if index is not None and index not in colours.values():
            colours[layer] = index
    for layer in layers:
        if layer not in colours:
            colours[layer] = next(i for i in itertools.count() if i not in colours.values())
    return {layer: colours[layer] for layer in layers}


def heat_labels(values: np.ndarray, bins: int = HEAT_BINS) -> np.ndarray:
    """Values in [0, 1] quantized to ``bins`` labels 0..bins-1 (the view colours by label).

    Parameters
    ----------
    values : (m,) float array; NaN counts as 0, values outside [0, 1] are clipped
    bins : int

    Returns
    -------
    (m,) int64 array
    """
    clipped = np.clip(np.nan_to_num(np.asarray(values, dtype=np.float64)), 0.0, 1.0)
    return np.minimum((clipped * bins).astype(np.int64), bins - 1)


def heat_top(values: np.ndarray, percentile: float = 95.0) -> float:
    """The value a relative heat map shows red (:func:`relative`): the values'
    ``percentile``, 0 for no values."""
    values = np.nan_to_num(np.asarray(values, dtype=np.float64))
    return float(np.percentile(values, percentile)) if values.size else 0.0


def relative(values: np.ndarray, percentile: float = 95.0) -> np.ndarray:
    """Values over their ``percentile`` (:func:`heat_top`), clipped to 1, so that a heat
    map spans blue to red whatever their scale: an indicator's flexibility is small on
    most faces and rarely nears 1, and its few largest values would leave the rest
    blue. All zeros stay zeros.

    Parameters
    ----------
    values : (m,) float array, >= 0
    percentile : float, the value shown red and above

    Returns
    -------
    (m,) float64 array in [0, 1]
    """
    values = np.nan_to_num(np.asarray(values, dtype=np.float64))
    top = heat_top(values, percentile)
    return np.minimum(values / top, 1.0) if top > 0 else np.zeros_like(values)


@dataclass(frozen=True)
class Legend:
    """What a heat map's colours stand for: ``low`` is drawn blue, ``high`` red, and with
    ``open_top`` every value above ``high`` red too."""

    title: str
    low: float
    high: float
    open_top: bool = False


def legend_html(legend: Legend, bins: int = HEAT_BINS) -> str:
    """A colour bar in HTML: the heat map's colours left to right, the range below."""
    stops = ", ".join("rgb({}, {}, {})".format(*heat_colour(label, bins)) for label in range(bins))
    top = f"{legend.high:.3g}" + (" and above" if legend.open_top else "")
    return (f'<div style="font-size: 0.8em"><b>{legend.title}</b>'
            f'<div style="height: 0.8em; background: linear-gradient(to right, {stops})"></div>'
            f'<div style="display: flex; justify-content: space-between">'
            f"<span>{legend.low:.3g}</span><span>{top}</span></div></div>")


def part_labels(parts: np.ndarray) -> np.ndarray:
    """A palette index per face from its stiff part (-1, flexible, stays -1).

    Parts share the palette's colours in turn: a partition has far more parts
    than there are colours that tell apart, and neighbouring parts are rarely
    numbered a palette's length apart.
    """
    parts = np.asarray(parts, dtype=np.int64)
    return np.where(parts >= 0, parts % len(PALETTE), -1)


def heat_colour(label: int, bins: int = HEAT_BINS) -> tuple[int, int, int]:
    """Blue (0) to red (1), the colours of the render nodes' heat maps."""
    x = (label + 0.5) / bins
    return int(255 * x), int(80 * (1 - abs(2 * x - 1))), int(255 * (1 - x))


def label_colour(overlay: str, label: int) -> tuple[int, int, int]:
    """The colour a label of an overlay is drawn in; -1 is the plain mesh."""
    if label < 0:
        return BASE_COLOUR
    if overlay in HEAT_OVERLAYS:
        return heat_colour(label)
    return PALETTE[label % len(PALETTE)]


def face_groups(labels: np.ndarray) -> dict[int, np.ndarray]:
    """Face ids per label, labels in increasing order.

    Parameters
    ----------
    labels : (m,) int array, a label per face

    Returns
    -------
    dict from each label present to the (k,) int64 array of its face ids
    """
    return {int(label): np.flatnonzero(labels == label) for label in np.unique(labels)}


def compact(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The vertices some faces use and the faces renumbered over them.

    Parameters
    ----------
    faces : (k, 3) int array, into a mesh's vertices

    Returns
    -------
    used : (u,) int64 array, sorted vertex ids of the mesh
    local : (k, 3) int64 array, faces as indices into ``used``
    """
    used, inverse = np.unique(np.asarray(faces, dtype=np.int64), return_inverse=True)
    return used, inverse.reshape(-1, 3)
