"""Stiff and flexible partitions of the target (paper section 3.2.1).

The target's flexibility comes from the source's (section 3.1.1) through the
correspondence map: each target face averages the flexibility of its
compatible source faces. The paper then starts with every face as its own
partition and merges neighbouring partitions while both faces are below a
threshold gamma (0.1); at the fixed point the partitions are exactly the
connected components of the face adjacency graph restricted to pairs of
adjacent faces that are both stiff, so they are computed in one pass with
``scipy.sparse.csgraph.connected_components``. Components of more than one
face are stiff parts (they copy the source's deformation); single faces are
flexible (they blend between stiff parts).

The threshold. The paper's gamma (0.1) is a fraction of the maximum
flexibility, which a handful of extreme faces set (a hoof, an ear that
flaps): on Sumner's camel with the horse gallop's flexibility, 85% of the
faces lie below 0.1 of the maximum and merge into one stiff part of 84% of
the mesh, so a scribble on the legs selects nothing. Here gamma is by default
a fraction of the 98th percentile of the target's flexibility
(:func:`flexibility_threshold`), which the tail of extreme faces does not
move: 0.08 of it cuts the camel's legs into 22-31 stiff parts, the largest
part (the densely meshed head) holding 33% of the faces, and on the
procedural creatures it lands near the paper's threshold (0.02-0.05 of the
maximum). ``scale="max"`` with ``gamma=0.1`` is the paper's rule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from animsynth.nodes.kernels.correspondence import map_face_field
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import face_adjacency

GAMMA = 0.08
SCALES = ("percentile98", "max")


def target_flexibility(correspondence: sp.csr_matrix, source_flexibility: np.ndarray) -> np.ndarray:
    """Flexibility of every target face, averaged from its compatible source faces.

    Parameters
    ----------
    correspondence : (m_t, m_s) sparse averaging operator (``correspondence.compatible_faces``)
    source_flexibility : (m_s,) float array in [0, 1] (``indicator.flexibility``)

    Returns
    -------
    (m_t,) float64 array in [0, 1]
    """
    return map_face_field(correspondence, source_flexibility)


def flexibility_threshold(flexibility: np.ndarray, gamma: float, scale: str = "percentile98") -> float:
    """The flexibility below which faces are stiff: ``gamma`` times a scale of the field.

    Parameters
    ----------
    flexibility : (m,) float array, the target's flexibility
    gamma : float, the fraction of the scale
    scale : "percentile98" (the 98th percentile, robust to a few extreme faces) or
        "max" (the paper's)

    Returns
    -------
    float; unchanged when the field is multiplied by a positive constant, up to that
    constant, so the partition does not depend on how the field was normalized.

    Examples
    --------
    >>> flexibility = np.r_[np.zeros(97), 0.5, 0.5, 40.0]   # one extreme face
    >>> flexibility_threshold(flexibility, 0.1, "max")
    4.0
    >>> round(flexibility_threshold(flexibility, 0.1), 6)
    0.05
    """
    if scale not in SCALES:
        raise InvalidInput(f"scale {scale!r} is not one of {list(SCALES)}")
    flexibility = np.asarray(flexibility, dtype=np.float64)
    if len(flexibility) == 0:
        return 0.0
    reference = flexibility.max() if scale == "max" else np.quantile(flexibility, 0.98)
    return float(gamma * reference)


def stiff_parts(faces: np.ndarray, flexibility: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """Stiff part of every face, -1 for flexible faces.

    Parameters
    ----------
    faces : (m, 3) int array
    flexibility : (m,) float array in [0, 1]
    gamma : float, faces below it are stiff candidates (an absolute value of the
        field, see :func:`flexibility_threshold`)

    Returns
    -------
    (m,) int64 array; stiff parts are numbered 0..P-1 in order of their
    lowest face index; -1 marks flexible faces.
    """
    flexibility = np.asarray(flexibility, dtype=np.float64)
    if flexibility.shape != (len(faces),):
        raise InvalidInput(
            f"flexibility has shape {flexibility.shape}, expected ({len(faces)},) for the mesh"
        )
    if not np.isfinite(flexibility).all():
        raise InvalidInput("flexibility contains NaN or Inf")
    m = len(faces)
    pairs = face_adjacency(faces)
    below = flexibility < gamma
    pairs = pairs[below[pairs[:, 0]] & below[pairs[:, 1]]]
    graph = sp.csr_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    _, component = connected_components(graph, directed=False)
    size = np.bincount(component)
    stiff = size[component] > 1
    # Renumber stiff components 0..P-1 by first appearance; np.unique sorts by label,
    # so map each label to the rank of its first face.
    labels, first = np.unique(component[stiff], return_index=True)
    rank = np.empty(len(labels), dtype=np.int64)
    rank[np.argsort(np.flatnonzero(stiff)[first])] = np.arange(len(labels))
    parts = np.full(m, -1, dtype=np.int64)
    parts[stiff] = rank[np.searchsorted(labels, component[stiff])]
    return parts


@dataclass(frozen=True, eq=False)
class Partition:
    """The target's stiff parts and the flexibility they were cut from.

    Attributes
    ----------
    parts : (m,) int64 array, stiff part per face (0..P-1), -1 for flexible faces
    flexibility : (m,) float64 array in [0, 1]
    """

    parts: np.ndarray
    flexibility: np.ndarray

    @property
    def n_parts(self) -> int:
        return int(self.parts.max(initial=-1)) + 1
