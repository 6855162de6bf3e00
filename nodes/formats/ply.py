"""Stanford PLY: ASCII and binary (little and big endian) reader, binary writer.

The reader takes the vertex positions from the ``x``, ``y``, ``z`` properties
of element ``vertex`` (any numeric type) and the polygons from the list
property ``vertex_indices`` (or ``vertex_index``) of element ``face`` (any
integer types), fan-triangulated. Every other element and property is
skipped, however it is typed.

Rows with list properties have variable length, so where a row starts depends
on all the rows before it. The reader first guesses that every row is as long
as the first (true for all-triangle meshes) and checks the guess in one
vectorized pass; if it fails, it computes "where does the next row start" for
every possible start offset at once and follows that map from the element's
first row by pointer doubling: ``log2(rows)`` numpy passes, no Python loop
over rows. ASCII bodies are handled the same way over tokens instead of bytes.

Header counts are checked against the body's size before anything is
allocated, and the body must end exactly where the header says. Element
counts have at most 18 digits, elements at most ``MAX_LIST_PROPERTIES`` list
properties (each costs the row search one pass over the body), and an element
without properties costs nothing whatever its count, so the work and memory of
a read stay linear in the file's size.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from animsynth.nodes.formats.atomic import atomic_write
from animsynth.nodes.formats.common import (
    PathLike,
    check_claimed_size,
    check_mesh_to_write,
    mesh_size,
    read_bytes,
    storage_dtype,
)
from animsynth.nodes.formats.polygons import fan_triangulate, ragged_positions
from animsynth.nodes.formats.text import tokenize
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Mesh, check_mesh, face_areas

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_FACE_LISTS = ("vertex_indices", "vertex_index")
_COUNT = re.compile(r"[0-9]{1,18}")  # element counts; more digits than int64 holds is corruption
# Finding variable-length rows costs one pass over the body per list property of the element.
MAX_LIST_PROPERTIES = 16


@dataclass(frozen=True)
class _Property:
    """One property of a PLY element; ``count`` is the list length type, None for scalars."""

    name: str
    item: np.dtype
    count: np.dtype | None = None


@dataclass
class _Element:
    name: str
    size: int
    header_line: int
    properties: list[_Property] = field(default_factory=list)


@dataclass(frozen=True)
class _Header:
    byte_order: str | None  # None for ASCII
    elements: list[_Element]
    body_offset: int


def read_ply(path: PathLike) -> Mesh:
    """Read a PLY file (ASCII or binary).

    Parameters
    ----------
    path : the .ply file

    Returns
    -------
    Mesh with (n, 3) vertices in file order and (m, 3) triangles.

    Raises
    ------
    InvalidInput
        naming the file and the header line, element row, body line (ASCII)
        or byte offset (binary): a bad header, counts the body cannot hold, a
        truncated body or trailing data, NaN/Inf coordinates, faces with fewer
        than 3 corners or out-of-range vertex indices.
    """
    data = read_bytes(path)
    header = _parse_header(data, path)
    body = _body(data, header, path)
    columns = body.read_elements(header.elements)
    vertex = _find_element(header, "vertex", path)
    face = _find_element(header, "face", path)
    vertices = _vertex_positions(body, vertex, columns["vertex"])
    faces = _face_triangles(body, face, columns["face"], len(vertices))
    check_mesh(vertices, faces, name=str(path))
    return Mesh(vertices, faces)


def _parse_header(data: bytes, path: PathLike) -> _Header:
    """Elements, properties and format from the ASCII header.

    Raises
    ------
    InvalidInput
        naming the header line that is wrong.
    """
    if not data.startswith(b"ply"):
        raise InvalidInput(f"{path}: not a PLY file (it does not start with 'ply')")
    marker = data.find(b"end_header")
    if marker < 0:
        raise InvalidInput(f"{path}: PLY header has no 'end_header' line (truncated file?)")
    newline = data.find(b"\n", marker)
    if newline < 0:
        raise InvalidInput(f"{path}: PLY file ends right after 'end_header': no body")
    lines = data[:marker].decode("ascii", errors="replace").splitlines()
    byte_order: str | None = None
    seen_format = False
    elements: list[_Element] = []
    for number, line in enumerate(lines[1:], start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        where = f"{path}: header line {number} '{line.strip()[:60]}'"
        if words[0] == "format":
            if len(words) != 3 or words[1] not in _FORMATS:
                raise InvalidInput(f"{where}: expected 'format ascii|binary_little_endian|"
                                   "binary_big_endian 1.0'")
            byte_order, seen_format = _FORMATS[words[1]], True
        elif words[0] == "element":
            if len(words) != 3 or not _COUNT.fullmatch(words[2]):
                raise InvalidInput(f"{where}: expected 'element NAME COUNT' with a COUNT "
                                   "of at most 18 digits")
            elements.append(_Element(words[1], int(words[2]), number))
        elif words[0] == "property":
            if not elements:
                raise InvalidInput(f"{where}: property before any element")
            elements[-1].properties.append(_parse_property(words, where, byte_order or "<"))
            if sum(p.count is not None for p in elements[-1].properties) > MAX_LIST_PROPERTIES:
                raise InvalidInput(f"{where}: element '{elements[-1].name}' has more than "
                                   f"{MAX_LIST_PROPERTIES} list properties (corrupt header?)")
        else:
            raise InvalidInput(f"{where}: unknown header keyword '{words[0]}'")
    if not seen_format:
        raise InvalidInput(f"{path}: PLY header has no 'format' line")
    return _Header(byte_order, elements, newline + 1)


def _parse_property(words: list[str], where: str, byte_order: str) -> _Property:
    """A property from its header line ``property TYPE NAME`` or ``property list T T NAME``."""
    types = words[2:-1] if words[1:2] == ["list"] else words[1:-1]
    if len(words) < 3 or len(types) != (2 if words[1] == "list" else 1):
        raise InvalidInput(f"{where}: expected 'property TYPE NAME' or "
                           "'property list COUNT_TYPE ITEM_TYPE NAME'")
    unknown = [t for t in types if t not in _TYPES]
    if unknown:
        raise InvalidInput(f"{where}: unknown property type '{unknown[0]}'")
    dtypes = [np.dtype(byte_order + _TYPES[t]) for t in types]
    if len(dtypes) == 2:
        if dtypes[0].kind not in "iu":
            raise InvalidInput(f"{where}: list count type must be an integer type")
        return _Property(words[-1], item=dtypes[1], count=dtypes[0])
    return _Property(words[-1], item=dtypes[0])


def _find_element(header: _Header, name: str, path: PathLike) -> _Element:
    for element in header.elements:
        if element.name == name:
            return element
    raise InvalidInput(f"{path}: PLY header has no 'element {name}'")


class _Body:
    """A PLY body as a sequence of units (bytes for binary, tokens for ASCII).

    Subclasses say how many units a value takes and how to read values at
    many unit offsets at once; :meth:`read_elements` walks the elements.
    """

    path: PathLike
    length: int  # units in the body
    unit: str  # what a unit is, for messages

    def units(self, dtype: np.dtype) -> int:
        raise NotImplementedError

    def read(self, offsets: np.ndarray, dtype: np.dtype) -> np.ndarray:
        """Values at unit offsets, as int64 for integer ``dtype`` (-1 where a text value
        is not an integer int64 holds) and float64 otherwise; offsets at or past the
        end read as 0."""
        raise NotImplementedError

    def where(self, offset: int) -> str:
        """A human location of a unit offset, for messages."""
        raise NotImplementedError

    def check_integers(self, offsets: np.ndarray) -> None:
        """Reject non-integer values where integers belong (only text bodies can hold them)."""

    def read_elements(self, elements: list[_Element]) -> dict[str, list]:
        """Offsets (and list lengths) of every property of every row of every element.

        Returns
        -------
        dict element name -> list, one entry per property, of ``(offsets, counts)``:
        offsets (rows,) int64 unit offsets of the value (of the first item for
        lists), counts (rows,) int64 list lengths or None for scalars.

        Raises
        ------
        InvalidInput
            a count the body cannot hold, a truncated body, or trailing data.
        """
        position = 0
        columns = {}
        for element in elements:
            if not element.properties:
                # Rows of nothing take no units, whatever the count: nothing to allocate.
                columns[element.name] = []
                continue
            least = sum(self.units(p.count if p.count is not None else p.item)
                        for p in element.properties)
            check_claimed_size(self.path, f"'element {element.name} {element.size}' "
                               f"(header line {element.header_line})",
                               element.size * least, self.length - position, self.unit)
            starts, position = self._row_starts(element, position)
            columns[element.name], _ = self._walk(element, starts)
            for prop, (items, _) in zip(element.properties, columns[element.name]):
                if prop.count is not None:
                    self.check_integers(items - self.units(prop.count))
        if position != self.length:
            raise InvalidInput(
                f"{self.path}: {self.length - position} {self.unit} after the last element "
                f"({self.where(position)}): the header's counts do not match the body"
            )
        return columns

    def _walk(
        self, element: _Element, starts: np.ndarray, keep_columns: bool = True
    ) -> tuple[list, np.ndarray]:
        """Follow one row's properties from each of many start offsets.

        Parameters
        ----------
        element : the element whose row layout to follow
        starts : (r,) int64 unit offsets
        keep_columns : bool; False skips the per-property offsets (only the ends are
            wanted), so that runs of scalar properties cost no pass over ``starts``

        Returns
        -------
        columns : list of (offsets, counts) per property, as in :meth:`read_elements`
            (empty without ``keep_columns``)
        ends : (r,) int64 offsets just past each row; ``length + 1`` where a
            row would run past the body or has a negative or impossible list length
        """
        overflow = self.length + 1
        position = starts
        columns = []
        pending = 0  # units of scalar properties not yet added to position
        for prop in element.properties:
            if prop.count is None:
                if keep_columns:
                    columns.append((np.minimum(position + pending, overflow), None))
                pending += self.units(prop.item)
                continue
            position = np.minimum(position + pending, overflow)
            pending = 0
            counts = self.read(position, prop.count)
            items = position + self.units(prop.count)
            if keep_columns:
                columns.append((items, counts))
            fits = (counts >= 0) & (counts <= self.length)
            position = np.where(fits, items + np.where(fits, counts, 0) * self.units(prop.item),
                                overflow)
            position = np.minimum(position, overflow)
        return columns, np.minimum(position + pending, overflow)

    def _row_starts(self, element: _Element, start: int) -> tuple[np.ndarray, int]:
        """Unit offsets of every row of an element, and where the element ends.

        Returns
        -------
        starts : (rows,) int64 array
        end : int

        Raises
        ------
        InvalidInput
            a row runs past the end of the body.
        """
        rows = element.size
        _, first_end = self._walk(element, np.array([start], dtype=np.int64))
        length = int(first_end[0]) - start
        if rows == 0:
            return np.zeros(0, dtype=np.int64), start
        guess = start + np.arange(rows, dtype=np.int64) * length
        _, ends = self._walk(element, guess)
        if np.array_equal(ends, guess + length):
            return guess, start + rows * length
        orbit = self._follow(element, start, rows)
        beyond = np.flatnonzero(orbit[1:] > self.length)
        if len(beyond):
            row = int(beyond[0])
            raise InvalidInput(
                f"{self.path}: element '{element.name}' row {row} "
                f"({self.where(int(orbit[row]))}) runs past the end of the file "
                f"(truncated body or wrong list length)"
            )
        return orbit[:-1], int(orbit[-1])

    def _follow(self, element: _Element, start: int, rows: int) -> np.ndarray:
        """Offsets of rows 0..rows (the last is the element's end) by pointer doubling.

        Returns
        -------
        (rows + 1,) int64 array; entries past the body are ``length + 1``.
        """
        # next_row[u] is where a row starting at offset start + u would end, relative to start.
        domain = np.arange(start, self.length + 2, dtype=np.int64)
        _, ends = self._walk(element, domain, keep_columns=False)
        jump = ends - start
        jump[-1] = len(domain) - 1  # the overflow offset maps to itself
        orbit = np.zeros(1, dtype=np.int64)
        while len(orbit) < rows + 1:
            orbit = np.concatenate([orbit, jump[orbit]])
            jump = jump[jump]
        return orbit[: rows + 1] + start


class _BinaryBody(_Body):
    def __init__(self, data: bytes, offset: int, path: PathLike) -> None:
        self.path = path
        self.unit = "bytes"
        self.length = len(data) - offset
        # Eight zero bytes of padding let a value be read at any offset up to the end.
        self.buf = np.frombuffer(data[offset:] + bytes(8), dtype=np.uint8)

    def units(self, dtype: np.dtype) -> int:
        return dtype.itemsize

    def read(self, offsets: np.ndarray, dtype: np.dtype) -> np.ndarray:
        offsets = np.minimum(offsets, self.length)
        if dtype.itemsize == 1:
            values = self.buf[offsets].view(dtype)
        else:
            values = self.buf[offsets[:, None] + np.arange(dtype.itemsize)].view(dtype).reshape(-1)
        with np.errstate(invalid="ignore"):  # a signaling NaN is reported as NaN, later
            return values.astype(np.int64 if dtype.kind in "iu" else np.float64)

    def where(self, offset: int) -> str:
        return f"body byte {offset}"


class _AsciiBody(_Body):
    def __init__(self, data: bytes, offset: int, path: PathLike) -> None:
        self.path = path
        self.unit = "values"
        self.tokens = tokenize(data[offset:], path, comments=False,
                               first_line=data[:offset].count(b"\n") + 1)
        self.length = len(self.tokens)
        values = self.tokens.parse(np.arange(self.length), np.float64, "value")
        self.values = np.append(values, 0.0)
        # Integer views: -1 (never a valid count or index) where a value is not an integer.
        integral = (np.abs(self.values) < 2.0**62) & (self.values == np.floor(self.values))
        self.integers = np.where(integral, self.values, -1).astype(np.int64)
        self.integral = integral

    def units(self, dtype: np.dtype) -> int:
        return 1

    def read(self, offsets: np.ndarray, dtype: np.dtype) -> np.ndarray:
        offsets = np.minimum(offsets, self.length)
        return self.integers[offsets] if dtype.kind in "iu" else self.values[offsets]

    def check_integers(self, offsets: np.ndarray) -> None:
        fractional = np.flatnonzero(~self.integral[np.minimum(offsets, self.length)])
        if len(fractional):
            offset = int(offsets[fractional[0]])
            raise InvalidInput(f"{self.path}: {self.where(offset)}: expected an integer, "
                               f"found {self.values[min(offset, self.length)]}")

    def where(self, offset: int) -> str:
        if offset >= self.length:
            return "end of file"
        return f"line {int(self.tokens.lines[offset])}"


def _body(data: bytes, header: _Header, path: PathLike) -> _Body:
    if header.byte_order is None:
        return _AsciiBody(data, header.body_offset, path)
    return _BinaryBody(data, header.body_offset, path)


def _vertex_positions(body: _Body, element: _Element, columns: list) -> np.ndarray:
    """The (n, 3) float64 positions from properties x, y, z of element vertex."""
    by_name = {p.name: (p, c) for p, c in zip(element.properties, columns)}
    xyz = []
    for axis in "xyz":
        if axis not in by_name or by_name[axis][0].count is not None:
            raise InvalidInput(f"{body.path}: element 'vertex' has no scalar property '{axis}'")
        prop, (offsets, _) = by_name[axis]
        xyz.append(body.read(offsets, prop.item).astype(np.float64))
    vertices = np.stack(xyz, axis=1)
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        row = int(np.argmax(bad))
        raise InvalidInput(f"{body.path}: element 'vertex' row {row} "
                           f"({body.where(int(columns[0][0][row]))}): NaN or Inf coordinate")
    return vertices


def _face_triangles(body: _Body, element: _Element, columns: list, n_vertices: int) -> np.ndarray:
    """The (m, 3) int64 triangles from the vertex index lists of element face."""
    found = [(p, c) for p, c in zip(element.properties, columns)
             if p.name in _FACE_LISTS and p.count is not None]
    if not found:
        raise InvalidInput(f"{body.path}: element 'face' has no list property 'vertex_indices'")
    prop, (offsets, sizes) = found[0]
    if prop.item.kind not in "iu":
        raise InvalidInput(f"{body.path}: element 'face' property '{prop.name}' "
                           f"has non-integer type {prop.item}")
    short = np.flatnonzero(sizes < 3)
    if len(short):
        row = int(short[0])
        raise InvalidInput(f"{body.path}: element 'face' row {row} ({body.where(int(offsets[row]))})"
                           f": needs at least 3 corners, has {sizes[row]}")
    polygon, within = ragged_positions(sizes)
    item_offsets = offsets[polygon] + within * body.units(prop.item)
    body.check_integers(item_offsets)
    corners = body.read(item_offsets, prop.item)
    bad = np.flatnonzero((corners < 0) | (corners >= n_vertices))
    if len(bad):
        i = int(bad[0])
        raise InvalidInput(
            f"{body.path}: element 'face' row {int(polygon[i])} "
            f"({body.where(int(item_offsets[i]))}): vertex index {corners[i]} out of range "
            f"for {n_vertices} vertices"
        )
    return fan_triangulate(corners, sizes)


def write_ply(
    path: PathLike,
    mesh: Mesh,
    face_colors: np.ndarray | None = None,
    vertex_colors: np.ndarray | None = None,
) -> None:
    """Write a mesh as binary little-endian PLY, optionally with a color per face and per vertex.

    Vertices are ``x y z``, float32 when float32 holds the mesh (see
    :mod:`.common`), else double; either reads back exactly. With vertex
    colors, ``uchar red green blue`` follow them. Faces are ``list uchar int
    vertex_indices`` followed, with face colors, by ``uchar red green blue``.
    Open3D, MeshLab and Blender show the vertex colors; plyfile and our reader
    see both.

    Parameters
    ----------
    path : the .ply file, replaced atomically
    mesh : Mesh with (n, 3) vertices and (m, 3) faces
    face_colors : (m, 3) array, optional; uint8 (0..255) or float in [0, 1]
    vertex_colors : (n, 3) array, optional; uint8 (0..255) or float in [0, 1]
        (:func:`vertex_average` of a face field gives them)

    Raises
    ------
    InvalidInput
        an unusable mesh or colors of the wrong shape or range; nothing is written.
    """
    check_mesh_to_write(path, mesh)
    colors = None if face_colors is None else _colors_as_bytes(path, face_colors, mesh.n_faces)
    at_vertices = None if vertex_colors is None else _colors_as_bytes(
        path, vertex_colors, mesh.n_vertices, "vertex_colors")
    fields = [("corners", "u1"), ("indices", "<i4", (3,))]
    if colors is not None:
        fields.append(("rgb", "u1", (3,)))
    records = np.empty(mesh.n_faces, dtype=fields)
    records["corners"] = 3
    records["indices"] = mesh.faces
    if colors is not None:
        records["rgb"] = colors
    color_header = "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    dtype = np.dtype(storage_dtype(mesh_size(mesh), mesh.vertices)).newbyteorder("<")
    coordinate = "float" if dtype.itemsize == 4 else "double"
    vertex_records = np.empty(mesh.n_vertices, dtype=[("xyz", dtype, (3,))] + (
        [("rgb", "u1", (3,))] if at_vertices is not None else []))
    vertex_records["xyz"] = mesh.vertices
    if at_vertices is not None:
        vertex_records["rgb"] = at_vertices
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by animsynth\n"
        f"element vertex {mesh.n_vertices}\n"
        f"property {coordinate} x\nproperty {coordinate} y\nproperty {coordinate} z\n"
        f"{color_header if at_vertices is not None else ''}"
        f"element face {mesh.n_faces}\nproperty list uchar int vertex_indices\n"
        f"{color_header if colors is not None else ''}end_header\n"
    )
    with atomic_write(path) as file:
        file.write(header.encode("ascii"))
        file.write(vertex_records.tobytes())
        file.write(records.tobytes())


def vertex_average(vertices: np.ndarray, faces: np.ndarray, face_values: np.ndarray) -> np.ndarray:
    """Area-weighted average of face values over the faces around each vertex.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    face_values : (m,) or (m, c) float array

    Returns
    -------
    (n,) or (n, c) float64 array; the plain mean of the faces around a vertex
    whose faces all have zero area, and 0 for a vertex no face uses.
    """
    values = np.asarray(face_values, dtype=np.float64)
    flat = values.reshape(len(faces), -1)
    areas = face_areas(vertices, faces)
    corners = faces.ravel()
    n = len(vertices)
    result = []
    for weights in (np.repeat(areas, 3), np.ones(3 * len(faces))):
        total = np.bincount(corners, weights=weights, minlength=n)
        sums = np.stack([np.bincount(corners, weights=weights * np.repeat(flat[:, c], 3),
                                     minlength=n) for c in range(flat.shape[1])], axis=1)
        result.append((sums, total))
    (sums, total), (plain_sums, plain_total) = result
    average = np.divide(sums, total[:, None], out=np.zeros_like(sums), where=total[:, None] > 0)
    plain = np.divide(plain_sums, plain_total[:, None], out=np.zeros_like(plain_sums),
                      where=plain_total[:, None] > 0)
    average = np.where(total[:, None] > 0, average, plain)
    return average.reshape((n,) + values.shape[1:])


def _colors_as_bytes(path: PathLike, colors: np.ndarray, count: int,
                     name: str = "face_colors") -> np.ndarray:
    """Colors as (count, 3) uint8: integers must be 0..255, floats in [0, 1]."""
    colors = np.asarray(colors)
    if colors.shape != (count, 3):
        raise InvalidInput(f"{path}: not written: {name} have shape {colors.shape}, "
                           f"expected ({count}, 3)")
    if colors.dtype.kind == "f":
        if not (np.isfinite(colors).all() and colors.min() >= 0 and colors.max() <= 1):
            raise InvalidInput(f"{path}: not written: float {name} must be in [0, 1]")
        return np.round(colors * 255).astype(np.uint8)
    if colors.dtype.kind not in "iu" or colors.min() < 0 or colors.max() > 255:
        raise InvalidInput(f"{path}: not written: integer {name} must be in 0..255")
    return colors.astype(np.uint8)
