"""Closed creature surfaces from round cones: a smooth-union distance field,
marching cubes, and the cleanup that makes the result usable downstream.

A creature's body is the smooth union of *round cones*, one per bone: the
convex hull of two spheres (radius ``r0`` at the bone's start, ``r1`` at its
end), optionally flattened across one direction so wings and tails are
blades rather than tubes. Its signed distance field is sampled on a regular
grid, one bone's bounding box at a time, and polygonized by scikit-image's
marching cubes (Lewiner et al. 2003, which resolves the ambiguous cube
configurations consistently, so the output of a closed level set is a closed
2-manifold with shared vertices).

Cleanup, so that deformation gradients are defined on every face:

- every marching-cubes vertex lies on a grid edge; it is moved to at least
  :data:`CORNER_MARGIN` of the edge length away from the edge's ends. Two
  vertices of one triangle then never coincide, and no three are collinear
  (a line meets the boundary of a cube's face in at most two points), so no
  face is degenerate;
- only the largest connected component is kept (a part thinner than the grid
  spacing can break off) and the vertices no face uses are dropped;
- faces are flipped, all together, if the signed volume is negative.

The grid spacing is searched so the triangle count lands near a requested
target: the count grows as the inverse square of the spacing, so a coarse
trial run predicts the spacing, and one correction run follows if the
prediction is off by more than :data:`COUNT_TOLERANCE`.

Nothing here knows about skeletons or the engine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.mesh import edge_face_incidence, face_areas, half_edges, vertex_components
from animsynth.nodes.kernels.parallel import threaded_blocks

# Marching-cubes vertices stay at least this fraction of a grid edge away
# from the edge's ends (see the module docstring).
CORNER_MARGIN = 0.1
# Triangles of the trial run that predicts the grid spacing.
TRIAL_TRIANGLES = 3000
# A predicted run this close (relative) to the requested count is kept.
COUNT_TOLERANCE = 0.04
# Empty cells around the surface, so the level set never touches the grid's border.
GRID_PADDING = 3
# Value of grid points no bone box covers: outside and far away.
FAR = np.float32(1e6)
# Slabs each cone's box is cut into along x, merged on the cores as they come free.
_SLABS = 8


@dataclass(frozen=True, eq=False)
class RoundCones:
    """Bone shapes: round cones, each the convex hull of two spheres, maybe flattened.

    Attributes
    ----------
    starts, ends : (b, 3) float64 arrays, the centers of the two spheres
    start_radii, end_radii : (b,) float64 arrays, with |r0 - r1| < |end - start|
    normals : (b, 3) float64 array, unit, perpendicular to each axis: the
        direction the cone is flattened across
    flatness : (b,) float64 array in (0, 1]: the cross-section's half-width
        along ``normals`` is ``flatness`` times the radius (1: round)
    blends : (b,) float64 array >= 0, width of the smooth union with the
        bones before it (0: a plain union)
    """

    starts: np.ndarray
    ends: np.ndarray
    start_radii: np.ndarray
    end_radii: np.ndarray
    normals: np.ndarray
    flatness: np.ndarray
    blends: np.ndarray

    @property
    def n_cones(self) -> int:
        return int(self.starts.shape[0])

    def subset(self, index: np.ndarray | slice) -> RoundCones:
        """The cones selected by ``index``, as a new :class:`RoundCones`."""
        return RoundCones(*(getattr(self, name)[index] for name in self.__dataclass_fields__))


def round_cone_distances(points: np.ndarray, cones: RoundCones) -> np.ndarray:
    """Signed distance of points to each round cone (negative inside).

    Exact outside a round (``flatness`` 1) cone; for a flattened cone the
    cross-section is an ellipse and the value is the distance measured with
    the flattened direction stretched, which has the right zero set and sign.

    Parameters
    ----------
    points : (p, 3) float array
    cones : RoundCones with b cones

    Returns
    -------
    (p, b) float64 array
    """
    units = _units(cones)
    offsets = points[:, None, :] - cones.starts[None]
    along = np.einsum("pbk,bk->pb", offsets, units)
    radial = offsets - along[..., None] * units[None]
    across = np.einsum("pbk,bk->pb", radial, cones.normals)
    rest_sq = np.maximum(np.einsum("pbk,pbk->pb", radial, radial) - across**2, 0.0)
    return _cone_distances(along, across, rest_sq, cones)


def _units(cones: RoundCones) -> np.ndarray:
    """(b, 3): the cones' unit axes."""
    axes = cones.ends - cones.starts
    return axes / np.linalg.norm(axes, axis=1)[:, None]


def _box_distances(cone: RoundCones, xs: np.ndarray, ys: np.ndarray,
                   zs: np.ndarray) -> np.ndarray:
    """:func:`round_cone_distances` of one cone at the points of a box of the grid.

    The box's points are all (x, y, z) of three coordinate lists, so every
    projection (along the axis, across the flattened normal, squared
    distance from the start) is a sum of three one-dimensional terms:
    summed by broadcasting, without the (p, 3) points, their offsets and
    the radial vectors (a third of the field's time at a million triangles).

    Parameters
    ----------
    cone : RoundCones with one cone
    xs, ys, zs : (a,), (b,), (c,) float arrays, the box's coordinates

    Returns
    -------
    (a, b, c) float64 array
    """
    unit, normal = _units(cone)[0], cone.normals[0]
    offsets = [(coordinates - start).reshape(shape) for coordinates, start, shape
               in zip((xs, ys, zs), cone.starts[0], ((-1, 1, 1), (1, -1, 1), (1, 1, -1)))]
    along = sum(w * d for w, d in zip(unit, offsets))
    # The radial part's component along the normal (the normal is across the axis).
    across = sum(w * d for w, d in zip(normal, offsets)) - along * float(normal @ unit)
    squared = sum(d * d for d in offsets)
    rest_sq = np.maximum(squared - along**2 - across**2, 0.0)
    return _cone_distances(along, across, rest_sq, cone)


def _cone_distances(along: np.ndarray, across: np.ndarray, rest_sq: np.ndarray,
                    cones: RoundCones) -> np.ndarray:
    """Signed distances from a point's coordinates in each cone's frame: ``along`` its
    axis from the start, ``across`` along its normal, and ``rest_sq`` the square of the
    rest of the distance from the axis; arrays that broadcast against the cones' (b,)."""
    lengths = np.linalg.norm(cones.ends - cones.starts, axis=-1)
    out = np.sqrt((across / cones.flatness) ** 2 + rest_sq)
    # In the (along, out) half-plane the side of the cone is the line tangent to
    # both circles, with outward normal (sin, cos), sin = (r0 - r1) / length.
    sine = (cones.start_radii - cones.end_radii) / lengths
    cosine = np.sqrt(1.0 - sine**2)
    tangential = along * cosine - out * sine
    side = along * sine + out * cosine - cones.start_radii
    start_sphere = np.hypot(along, out) - cones.start_radii
    end_sphere = np.hypot(along - lengths, out) - cones.end_radii
    return np.where(tangential < 0.0, start_sphere,
                    np.where(tangential > lengths * cosine, end_sphere, side))


def smooth_minimum(a: np.ndarray, b: np.ndarray, width: float) -> np.ndarray:
    """Polynomial smooth minimum: min(a, b) where they differ by more than ``width``.

    Parameters
    ----------
    a, b : float arrays of one shape
    width : float >= 0, the blend width (0 gives the plain minimum)

    Returns
    -------
    float array, shape of ``a``; at most ``width / 4`` below min(a, b).
    """
    if width <= 0.0:
        return np.minimum(a, b)
    h = np.maximum(width - np.abs(a - b), 0.0) / width
    return np.minimum(a, b) - h * h * (width / 4.0)


@dataclass(frozen=True)
class Grid:
    """A regular sampling grid: point (i, j, k) is ``origin + spacing * (i, j, k)``."""

    origin: np.ndarray
    spacing: float
    shape: tuple[int, int, int]


def grid_around(cones: RoundCones, spacing: float) -> Grid:
    """The grid of a spacing that holds every cone with :data:`GRID_PADDING` empty cells.

    Parameters
    ----------
    cones : RoundCones
    spacing : float > 0

    Returns
    -------
    Grid
    """
    low, high = _cone_boxes(cones, margin=0.0)
    low, high = low.min(axis=0), high.max(axis=0)
    pad = (GRID_PADDING + 1) * spacing + cones.blends.max()
    origin = low - pad
    shape = tuple(int(n) for n in np.ceil((high + pad - origin) / spacing).astype(int) + 1)
    return Grid(origin=origin, spacing=float(spacing), shape=shape)


def _cone_boxes(cones: RoundCones, margin: float) -> tuple[np.ndarray, np.ndarray]:
    radius = np.maximum(cones.start_radii, cones.end_radii)[:, None] + margin
    low = np.minimum(cones.starts, cones.ends) - radius
    high = np.maximum(cones.starts, cones.ends) + radius
    return low, high


def union_field(cones: RoundCones, grid: Grid) -> np.ndarray:
    """Smooth union of the cones' distance fields, sampled on a grid.

    Each cone is evaluated only inside its bounding box widened by its blend
    width and two cells: beyond that its distance exceeds the blend width
    wherever the field is near zero, so the smooth minimum there is the plain
    minimum and the level set is exact. Cones are merged in order.

    Parameters
    ----------
    cones : RoundCones
    grid : Grid

    Returns
    -------
    grid.shape float32 array, negative inside; :data:`FAR` where no cone reaches.
    """
    field = np.full(grid.shape, FAR, dtype=np.float32)
    low, high = _cone_boxes(cones, margin=0.0)
    margins = cones.blends + 2.0 * grid.spacing
    first = np.floor((low - margins[:, None] - grid.origin) / grid.spacing).astype(int)
    last = np.ceil((high + margins[:, None] - grid.origin) / grid.spacing).astype(int)
    first = np.clip(first, 0, np.array(grid.shape) - 1)
    last = np.clip(last, 0, np.array(grid.shape) - 1)
    for b in range(cones.n_cones):
        box = tuple(slice(first[b, a], last[b, a] + 1) for a in range(3))
        _merge_cone(field, box, cones.subset(slice(b, b + 1)), float(cones.blends[b]),
                    *(grid.origin[a] + grid.spacing * np.arange(first[b, a], last[b, a] + 1)
                      for a in range(3)))
    return field


def _merge_cone(field: np.ndarray, box: tuple[slice, slice, slice], cone: RoundCones,
                blend: float, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray) -> None:
    """The smooth minimum of ``field[box]`` and one cone's distances at the box's points
    (coordinates ``xs``, ``ys``, ``zs``), in place. It is taken point by point, so
    slabs of the box along x are merged on every core at once."""
    def merge(slab: slice) -> None:
        rows = (slice(box[0].start + slab.start, box[0].start + min(slab.stop, len(xs))),
                *box[1:])
        distance = _box_distances(cone, xs[slab], ys, zs)
        field[rows] = smooth_minimum(field[rows].astype(np.float64), distance, blend)

    threaded_blocks(merge, len(xs), -(-len(xs) // _SLABS))


def vertices_off_grid_corners(grid_vertices: np.ndarray, margin: float = CORNER_MARGIN) -> np.ndarray:
    """Marching-cubes vertices moved at least ``margin`` of a cell away from grid points.

    A vertex on a grid edge has two integer coordinates (in cell units); its
    third is clamped into ``[floor + margin, floor + 1 - margin]``. Vertices
    not on an edge are returned unchanged.

    Parameters
    ----------
    grid_vertices : (n, 3) float array, in grid index units
    margin : float in [0, 0.5)

    Returns
    -------
    (n, 3) float64 array
    """
    base = np.floor(grid_vertices)
    fraction = grid_vertices - base
    on_edge = (fraction == 0.0).sum(axis=1) >= 2
    clamped = base + np.where(fraction == 0.0, 0.0, np.clip(fraction, margin, 1.0 - margin))
    return np.where(on_edge[:, None], clamped, grid_vertices).astype(np.float64)


def largest_component(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The connected component with the most faces, with unused vertices dropped.

    Vertices keep their relative order.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    vertices : (n', 3) float64 array
    faces : (m', 3) int64 array, indices into the returned vertices
    """
    _, labels = vertex_components(len(vertices), faces)
    face_labels = labels[faces[:, 0]]
    keep = face_labels == np.argmax(np.bincount(face_labels))
    faces = faces[keep]
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    renumber = np.cumsum(used) - 1
    return vertices[used].astype(np.float64), renumber[faces].astype(np.int64)


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by a closed mesh; positive when faces are counter-clockwise from outside.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    float
    """
    corners = vertices[faces]
    # Relative to the centroid, so a far-away mesh loses no precision.
    corners = corners - vertices.mean(axis=0)
    triple = np.einsum("mk,mk->m", corners[:, 0], np.cross(corners[:, 1], corners[:, 2]))
    return float(triple.sum() / 6.0)


def euler_characteristic(n_vertices: int, faces: np.ndarray) -> int:
    """V - E + F; 2 for a closed surface of genus 0.

    Parameters
    ----------
    n_vertices : int
    faces : (m, 3) int array

    Returns
    -------
    int
    """
    edges, _, _ = edge_face_incidence(faces)
    return int(n_vertices - len(edges) + len(faces))


def closed_surface_problems(vertices: np.ndarray, faces: np.ndarray) -> list[str]:
    """What keeps a mesh from being a closed, oriented, clean 2-manifold.

    Checks: every edge on exactly two faces, every directed edge once (a
    consistent orientation), positive signed volume (outward), no face of
    zero area, no vertex that no face uses.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    list of str, empty when the mesh is all of that.
    """
    problems = []
    _, _, counts = edge_face_incidence(faces)
    if np.any(counts != 2):
        problems.append(f"{int(np.sum(counts == 1))} boundary and "
                        f"{int(np.sum(counts > 2))} non-manifold edges")
    directed = np.unique(half_edges(faces), axis=0)
    if len(directed) != 3 * len(faces):
        problems.append(f"{3 * len(faces) - len(directed)} edges used twice in one direction "
                        "(inconsistent orientation)")
    if signed_volume(vertices, faces) <= 0.0:
        problems.append("signed volume is not positive (faces point inward)")
    degenerate = int(np.sum(face_areas(vertices, faces) <= 0.0))
    if degenerate:
        problems.append(f"{degenerate} faces of zero area")
    unused = len(vertices) - len(np.unique(faces))
    if unused:
        problems.append(f"{unused} vertices no face uses")
    return problems


def polygonized_field(field: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """The zero level set of a grid field as a clean, closed, outward triangle mesh.

    Parameters
    ----------
    field : grid.shape float array, negative inside, positive on the grid's border
    grid : Grid

    Returns
    -------
    vertices : (n, 3) float64 array, world coordinates
    faces : (m, 3) int64 array, counter-clockwise seen from outside
    """
    from skimage.measure import marching_cubes

    # A grid value of exactly zero would put a vertex on a grid point, where
    # the edge it belongs to can no longer be told; nudge such values outside.
    nudge = np.float32(1e-3 * grid.spacing)
    field = np.where(np.abs(field) < nudge, nudge, field)
    grid_vertices, faces, _, _ = marching_cubes(field, level=0.0)
    vertices = grid.origin + grid.spacing * vertices_off_grid_corners(grid_vertices)
    vertices, faces = largest_component(vertices, faces.astype(np.int64))
    if signed_volume(vertices, faces) < 0.0:
        faces = faces[:, ::-1].copy()
    return vertices, faces


def cone_surface(cones: RoundCones, triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """Closed outward surface of the cones' smooth union with about ``triangles`` faces.

    Parameters
    ----------
    cones : RoundCones
    triangles : int > 0, the face count to aim for

    Returns
    -------
    vertices : (n, 3) float64 array
    faces : (m, 3) int64 array, m within a few percent of ``triangles`` unless
        thin parts drop out at coarse spacings
    """
    # Seed the trial spacing from the cones' side areas: marching cubes makes
    # about three triangles per spacing^2 of surface.
    lengths = np.linalg.norm(cones.ends - cones.starts, axis=1)
    area = np.sum(np.pi * (cones.start_radii + cones.end_radii) * lengths)
    spacing = np.sqrt(3.0 * area / min(triangles, TRIAL_TRIANGLES))
    for _ in range(3):
        grid = grid_around(cones, spacing)
        vertices, faces = polygonized_field(union_field(cones, grid), grid)
        ratio = len(faces) / triangles
        if abs(ratio - 1.0) <= COUNT_TOLERANCE:
            break
        spacing *= np.sqrt(ratio)
    return vertices, faces
