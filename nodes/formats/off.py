"""Object File Format (OFF), ASCII.

Header keyword ``OFF`` (also with the ``C``, ``N``, ``ST`` prefixes, whose
extra per-vertex values are ignored), then ``n_vertices n_faces n_edges``
(on the keyword's line or the next), one vertex a line and one polygon a line
(``k i_1 ... i_k`` with optional color values after). Indices are 0-based.
``#`` comments are skipped. Binary OFF and 4D/nD variants are rejected.
"""

from __future__ import annotations

import numpy as np

from animsynth.nodes.formats.common import PathLike, read_bytes
from animsynth.nodes.formats.polygons import fan_triangulate, ragged_positions
from animsynth.nodes.formats.text import Tokens, tokenize
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Mesh, check_mesh

_KEYWORDS = {b"OFF", b"COFF", b"NOFF", b"CNOFF", b"STOFF", b"STCOFF", b"STNOFF", b"STCNOFF"}


def read_off(path: PathLike) -> Mesh:
    """Read an ASCII OFF file.

    Parameters
    ----------
    path : the .off file

    Returns
    -------
    Mesh with (n, 3) vertices in file order and (m, 3) triangles.

    Raises
    ------
    InvalidInput
        naming the file and line: a missing keyword or counts, counts larger
        than the file's lines, short vertex or face lines, non-numbers,
        NaN/Inf, out-of-range indices.
    """
    tokens = tokenize(read_bytes(path), path, comments=True)
    first, count = tokens.statements()
    if len(first) == 0 or tokens.text(first[0]).encode() not in _KEYWORDS:
        raise InvalidInput(f"{path}: line 1: not an ASCII OFF file (expected the keyword 'OFF')")
    if count[0] >= 3:
        counts_at, body = first[0] + 1, 1
    elif len(first) > 1 and count[1] >= 2:
        counts_at, body = first[1], 2
    else:
        raise InvalidInput(f"{path}: line 1: 'OFF' must be followed by 'n_vertices n_faces n_edges'")
    n_vertices, n_faces = (int(c) for c in tokens.parse(counts_at + np.arange(2), np.int64, "count"))
    available = len(first) - body
    if n_vertices < 0 or n_faces < 0 or n_vertices + n_faces > available:
        raise InvalidInput(
            f"{path}: line {int(tokens.lines[counts_at])}: header counts {n_vertices} vertices and "
            f"{n_faces} faces, but only {available} lines follow (truncated file or wrong count)"
        )
    vertex_lines = slice(body, body + n_vertices)
    face_lines = slice(body + n_vertices, body + n_vertices + n_faces)
    vertices = _vertices(tokens, first[vertex_lines], count[vertex_lines])
    faces = _faces(tokens, first[face_lines], count[face_lines], n_vertices)
    check_mesh(vertices, faces, name=str(path))
    return Mesh(vertices, faces)


def _vertices(tokens: Tokens, first: np.ndarray, count: np.ndarray) -> np.ndarray:
    """(n, 3) float64 coordinates from the first three values of each vertex line."""
    short = np.flatnonzero(count < 3)
    if len(short):
        raise tokens.error(first[short[0]], f"vertex needs 3 coordinates, found {count[short[0]]}")
    indices = (first[:, None] + np.arange(3)).ravel()
    vertices = tokens.parse(indices, np.float64, "vertex coordinate").reshape(-1, 3)
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise tokens.error(first[np.argmax(bad)], "vertex has a NaN or Inf coordinate")
    return vertices


def _faces(tokens: Tokens, first: np.ndarray, count: np.ndarray, n_vertices: int) -> np.ndarray:
    """(m, 3) int64 triangles from the face lines ``k i_1 ... i_k [color]``."""
    sizes = tokens.parse(first, np.int64, "corner count")
    bad = np.flatnonzero((sizes < 3) | (sizes > count - 1))
    if len(bad):
        line = bad[0]
        raise tokens.error(first[line], f"face declares {sizes[line]} corners and lists "
                                        f"{count[line] - 1} values (needs at least 3 corners)")
    polygon, within = ragged_positions(sizes)
    corner = first[polygon] + 1 + within
    corners = tokens.parse(corner, np.int64, "vertex index")
    out = np.flatnonzero((corners < 0) | (corners >= n_vertices))
    if len(out):
        i = out[0]
        raise tokens.error(corner[i], f"vertex index {corners[i]} out of range for "
                                      f"{n_vertices} vertices")
    return fan_triangulate(corners, sizes)
