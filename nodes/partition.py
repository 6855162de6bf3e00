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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from animsynth.graph import In, Node, Out, Param, register, types
from animsynth.nodes.correspondence import map_face_field
from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.mesh import face_adjacency

GAMMA = 0.1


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


def stiff_parts(faces: np.ndarray, flexibility: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """Stiff part of every face, -1 for flexible faces.

    Parameters
    ----------
    faces : (m, 3) int array
    flexibility : (m,) float array in [0, 1]
    gamma : float, faces below it are stiff candidates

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


@register
class PartitionNode(Node):
    """Stiff and flexible partitions of the target (3.2.1), from the source's flexibility."""

    type_id = "partition"
    inputs = {"flexibility": In(types.FaceField, doc="the source's (indicator node)"),
              "correspondence": In(types.Correspondence),
              "mesh": In(types.Mesh, doc="the target")}
    outputs = {"partition": Out(types.Partition)}
    params = {"gamma": Param("float", GAMMA, range=(0.0, 1.0),
                             doc="adjacent faces both below it merge into a stiff part")}

    def compute(self, ctx, flexibility, correspondence, mesh, gamma):
        target = target_flexibility(correspondence, flexibility)
        return Partition(stiff_parts(mesh.faces, target, gamma), target)
