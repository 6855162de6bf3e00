"""Marker files: one ``source_vertex target_vertex`` pair a line, 0-based, ``#`` comments."""

from __future__ import annotations

import numpy as np

from animsynth.nodes.formats.common import PathLike, read_bytes
from animsynth.nodes.formats.text import tokenize
from animsynth.nodes.kernels.errors import InvalidInput


def read_markers(
    path: PathLike, n_source: int | None = None, n_target: int | None = None
) -> np.ndarray:
    """Read marker pairs, checking them against the meshes' vertex counts when given.

    Parameters
    ----------
    path : the marker text file
    n_source : int, optional, vertices of the source mesh
    n_target : int, optional, vertices of the target mesh

    Returns
    -------
    (p, 2) int64 array; column 0 source vertices, column 1 target vertices.

    Raises
    ------
    InvalidInput
        naming the file and line: a line without exactly two values, a
        non-integer, a negative or out-of-range vertex; or a file with no pairs.
    """
    tokens = tokenize(read_bytes(path), path, comments=True)
    first, count = tokens.statements()
    wrong = np.flatnonzero(count != 2)
    if len(wrong):
        line = wrong[0]
        raise tokens.error(first[line], f"expected 'source_vertex target_vertex', "
                                        f"found {count[line]} values")
    if len(first) == 0:
        raise InvalidInput(f"{path}: no marker pairs")
    indices = (first[:, None] + np.arange(2)).ravel()
    pairs = tokens.parse(indices, np.int64, "vertex index").reshape(-1, 2)
    for column, (side, limit) in enumerate((("source", n_source), ("target", n_target))):
        values = pairs[:, column]
        bad = np.flatnonzero((values < 0) | (values >= (limit if limit is not None else np.inf)))
        if len(bad):
            row = bad[0]
            bound = f"for {limit} {side} vertices" if limit is not None else "(0-based)"
            raise tokens.error(indices[2 * row + column],
                               f"{side} vertex {values[row]} out of range {bound}")
    return pairs


def inline_markers(pairs: list, n_source: int | None, n_target: int | None) -> np.ndarray:
    """Marker pairs given in the graph, checked like a marker file.

    Parameters
    ----------
    pairs : list of [source_vertex, target_vertex]
    n_source, n_target : vertex counts to check against, or None

    Returns
    -------
    (p, 2) int64 array
    """
    try:
        markers = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    except (TypeError, ValueError):
        raise InvalidInput("pairs: expected a list of [source_vertex, target_vertex]") from None
    if len(markers) == 0 or len(markers) != len(pairs):
        raise InvalidInput("pairs: expected a non-empty list of [source_vertex, target_vertex]")
    for column, count, name in ((0, n_source, "source"), (1, n_target, "target")):
        bad = (markers[:, column] < 0) | (count is not None and markers[:, column] >= count)
        if np.any(bad):
            row = int(np.flatnonzero(bad)[0])
            raise InvalidInput(f"pairs[{row}]: {name} vertex {int(markers[row, column])} "
                               f"is out of range" + (f" for {count} vertices" if count else ""))
    return markers
