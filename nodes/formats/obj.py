"""Wavefront OBJ: our own reader, which keeps vertices exactly as the file lists them.

Vertex order and count are what markers and animations index, so every ``v``
line becomes one vertex, in file order, including vertices no face uses.
``f`` lines may be polygons (fan-triangulated), may use ``v``, ``v/vt``,
``v//vn`` or ``v/vt/vn`` corners, and 1-based or negative (relative) indices.
``#`` comments are skipped; other statements (``vn``, ``vt``, ``g``, ``usemtl``,
``l`` ...) are ignored. Line continuations with a trailing backslash are not
supported.
"""

from __future__ import annotations

import numpy as np

from animsynth.nodes.formats.atomic import atomic_write
from animsynth.nodes.formats.common import (
    PathLike,
    check_mesh_to_write,
    mesh_size,
    read_bytes,
    storage_dtype,
)
from animsynth.nodes.formats.polygons import fan_triangulate, ragged_positions
from animsynth.nodes.formats.text import Tokens, tokenize
from animsynth.nodes.kernels.mesh import Mesh, check_mesh

_SLASH = ord("/")


def read_obj(path: PathLike) -> Mesh:
    """Read an OBJ file, keeping every vertex in file order.

    Parameters
    ----------
    path : the .obj file

    Returns
    -------
    Mesh with (n, 3) vertices (one per ``v`` line) and (m, 3) triangles.

    Raises
    ------
    InvalidInput
        naming the file and line: a ``v`` with fewer than 3 coordinates or a
        non-number, NaN/Inf coordinates, a face with fewer than 3 corners, a
        vertex index out of range; or a file with no faces.
    """
    tokens = tokenize(read_bytes(path), path, comments=True)
    first, count = tokens.statements()
    is_vertex = tokens.is_word(first, b"v")
    is_face = tokens.is_word(first, b"f")
    vertices = _vertices(tokens, first[is_vertex], count[is_vertex])
    # Negative indices count back from the last vertex defined before the face's line.
    defined_before = np.cumsum(is_vertex)[is_face]
    faces = _faces(tokens, first[is_face], count[is_face] - 1, defined_before, len(vertices))
    check_mesh(vertices, faces, name=str(path))
    return Mesh(vertices, faces)


def _vertices(tokens: Tokens, first: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Coordinates of the ``v`` statements.

    Parameters
    ----------
    tokens : Tokens of the file
    first : (n,) int array, the ``v`` token of each vertex statement
    count : (n,) int array, tokens on each of those lines

    Returns
    -------
    (n, 3) float64 array; extra values (w, colors) are ignored.
    """
    short = np.flatnonzero(count < 4)
    if len(short):
        line = short[0]
        raise tokens.error(
            first[line], f"'v' needs 3 coordinates, found {count[line] - 1} (truncated file?)"
        )
    indices = (first[:, None] + np.arange(1, 4)).ravel()
    vertices = tokens.parse(indices, np.float64, "vertex coordinate").reshape(-1, 3)
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise tokens.error(first[np.argmax(bad)], "vertex has a NaN or Inf coordinate")
    return vertices


def _faces(
    tokens: Tokens,
    first: np.ndarray,
    sizes: np.ndarray,
    defined_before: np.ndarray,
    n_vertices: int,
) -> np.ndarray:
    """Triangles of the ``f`` statements, 0-based.

    Parameters
    ----------
    tokens : Tokens of the file
    first : (p,) int array, the ``f`` token of each face statement
    sizes : (p,) int array, corners of each face
    defined_before : (p,) int array, vertices defined before each face's line
    n_vertices : int, vertices in the whole file

    Returns
    -------
    (sum(sizes - 2), 3) int64 array
    """
    short = np.flatnonzero(sizes < 3)
    if len(short):
        face = short[0]
        raise tokens.error(
            first[face], f"face needs at least 3 corners, found {sizes[face]} (truncated file?)"
        )
    polygon, within = ragged_positions(sizes)
    corner = first[polygon] + 1 + within
    starts = tokens.starts[corner]
    # The vertex index is what precedes the first '/' of a corner such as 12/5/7 or 12//7.
    slashes = np.append(np.flatnonzero(tokens.buf == _SLASH), len(tokens.buf))
    ends = np.minimum(tokens.ends[corner], slashes[np.searchsorted(slashes, starts)])
    empty = np.flatnonzero(ends == starts)
    if len(empty):
        i = corner[empty[0]]
        raise tokens.error(i, f"face corner '{tokens.text(i)}' has no vertex index")
    written = tokens.parse(corner, np.int64, "vertex index", ends=ends)
    relative_base = defined_before[polygon]
    resolved = np.where(written > 0, written - 1, relative_base + written)
    bad = np.flatnonzero((written == 0) | (resolved < 0) | (resolved >= n_vertices))
    if len(bad):
        i = bad[0]
        raise tokens.error(
            corner[i], _index_problem(int(written[i]), int(relative_base[i]), n_vertices)
        )
    return fan_triangulate(resolved, sizes)


def _index_problem(written: int, defined_before: int, n_vertices: int) -> str:
    """Why an OBJ vertex index is out of range, for the message."""
    if written == 0:
        return "vertex index 0 is invalid (OBJ indices start at 1)"
    if written < 0:
        return (
            f"relative vertex index {written} reaches before the first vertex "
            f"(only {defined_before} defined before this line)"
        )
    return f"vertex index {written} out of range: the file has {n_vertices} vertices"


def write_obj(path: PathLike, mesh: Mesh) -> None:
    """Write a mesh as OBJ: ``v`` lines in vertex order, then 1-based ``f`` lines.

    When float32 holds the mesh (see :mod:`.common`), coordinates are rounded
    to float32 and printed with 9 significant digits: reading the file and
    rounding to float32 gives those float32 values exactly. Otherwise (a mesh
    far from the origin) they are printed with 17 significant digits, which
    read back as exactly the float64 values written.

    Parameters
    ----------
    path : the .obj file, replaced atomically
    mesh : Mesh with (n, 3) vertices and (m, 3) faces

    Raises
    ------
    InvalidInput
        the mesh has NaN/Inf coordinates, bad indices or no faces; nothing is written.
    """
    check_mesh_to_write(path, mesh)
    header = f"# written by animsynth: {mesh.n_vertices} vertices, {mesh.n_faces} faces\n"
    if storage_dtype(mesh_size(mesh), mesh.vertices) == np.float32:
        vertices, row = mesh.vertices.astype(np.float32), b"v %.9g %.9g %.9g\n"
    else:
        vertices, row = mesh.vertices, b"v %.17g %.17g %.17g\n"
    with atomic_write(path) as file:
        file.write(header.encode())
        file.write(_format_rows(row, vertices))
        file.write(_format_rows(b"f %d %d %d\n", mesh.faces + 1))


def _format_rows(row_format: bytes, rows: np.ndarray) -> bytes:
    """Format every row of an array with one C-level ``%`` over the whole array.

    Parameters
    ----------
    row_format : bytes with one conversion per column, ending in a newline
    rows : (r, c) array

    Returns
    -------
    bytes
    """
    return (row_format * len(rows)) % tuple(rows.ravel().tolist())
