"""One entry point per kind of data, choosing the format by file extension.

========================  =====================================================
read_mesh                 .obj .ply .off .npz .usd .usda .usdc
read_animation            .npz .glb .usd .usda .usdc; .pc2 .mdd (+ reference mesh);
                          a folder, glob or ``#`` pattern of .obj/.ply frames
read_markers              any text file
write_mesh                .obj .ply (optionally with per-face and per-vertex
                          colors) .npz .usd .usda .usdc
write_animation           .npz .pc2 .mdd .glb .usd .usda .usdc; a folder or ``#`` pattern
                          (``out/frame_####.obj``) for an OBJ/PLY sequence
========================  =====================================================

Extensions are matched case-insensitively. See each format's module for its
details (:mod:`.obj`, :mod:`.ply`, :mod:`.off`, :mod:`.npz`,
:mod:`.pointcache`, :mod:`.gltf`, :mod:`.usd`, :mod:`.sequence`). USD needs
Pixar's ``usd-core`` (imported only when a USD file is read or written).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from animsynth.nodes.formats.common import PathLike
from animsynth.nodes.formats.gltf import read_glb, write_glb
from animsynth.nodes.formats.markers import read_markers
from animsynth.nodes.formats.npz import (
    read_animation_npz,
    read_mesh_npz,
    write_animation_npz,
    write_mesh_npz,
)
from animsynth.nodes.formats.obj import read_obj, write_obj
from animsynth.nodes.formats.off import read_off
from animsynth.nodes.formats.ply import read_ply, write_ply
from animsynth.nodes.formats.pointcache import read_mdd, read_pc2, write_mdd, write_pc2
from animsynth.nodes.formats.sequence import is_sequence_path, read_sequence, write_sequence
from animsynth.nodes.formats.usd import (
    USD_SUFFIXES,
    read_usd,
    read_usd_mesh,
    write_usd_animation,
    write_usd_mesh,
)
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh

__all__ = ["read_animation", "read_markers", "read_mesh", "write_animation", "write_mesh"]

MESH_READERS: dict[str, Callable[[PathLike], Mesh]] = {
    ".obj": read_obj, ".ply": read_ply, ".off": read_off, ".npz": read_mesh_npz,
    **dict.fromkeys(USD_SUFFIXES, read_usd_mesh),
}
POINT_CACHE_READERS = {".pc2": read_pc2, ".mdd": read_mdd}
ANIMATION_WRITERS: dict[str, Callable[[PathLike, Animation], None]] = {
    ".npz": write_animation_npz, ".pc2": write_pc2, ".mdd": write_mdd, ".glb": write_glb,
    **dict.fromkeys(USD_SUFFIXES, write_usd_animation),
}


def _suffix(path: PathLike, known: dict | tuple, what: str) -> str:
    """The lower-case extension of ``path``, which must be one of ``known``."""
    suffix = Path(path).suffix.lower()
    if suffix not in known:
        raise InvalidInput(f"{path}: cannot {what} '{suffix or 'no extension'}' files "
                           f"(known: {', '.join(known)})")
    return suffix


def read_mesh(path: PathLike) -> Mesh:
    """Read a triangle mesh, keeping the file's vertex order and count.

    Parameters
    ----------
    path : .obj, .ply, .off, .npz, or .usd/.usda/.usdc (the first Mesh prim's
        default points) file

    Returns
    -------
    Mesh with (n, 3) float64 vertices and (m, 3) int64 faces; polygons are
    fan-triangulated.

    Raises
    ------
    InvalidInput
        an unknown extension, or a file that is not a usable mesh (naming the
        file and the line or header field).
    """
    return MESH_READERS[_suffix(path, MESH_READERS, "read meshes from")](path)


def read_animation(
    path: PathLike, reference: Mesh | PathLike | None = None, fps: float | None = None
) -> Animation:
    """Read a mesh animation.

    Parameters
    ----------
    path : .npz, .glb or .usd/.usda/.usdc (which hold their own reference
        mesh), .pc2 or .mdd
        (which need ``reference``), or a folder, glob (``walk/*.obj``) or
        frame pattern (``walk/frame_####.obj``) of OBJ/PLY frame files
    reference : Mesh or mesh file, the rest pose; required for point caches,
        optional for frame sequences, refused for .npz and .glb
    fps : float, optional; overrides the file's rate (default 24 where a
        format stores none)

    Returns
    -------
    Animation with (k, n, 3) frames

    Raises
    ------
    InvalidInput
        an unknown extension, a missing or superfluous reference, or a bad file.
    """
    if is_sequence_path(path):
        return read_sequence(path, reference, fps)
    suffix = _suffix(path, (".npz", ".glb", *USD_SUFFIXES, *POINT_CACHE_READERS),
                     "read animations from")
    if suffix in POINT_CACHE_READERS:
        if reference is None:
            raise InvalidInput(f"{path}: a {suffix} point cache holds only positions: "
                               "give the reference mesh it animates")
        mesh = reference if isinstance(reference, Mesh) else read_mesh(reference)
        return POINT_CACHE_READERS[suffix](path, mesh, fps)
    if reference is not None:
        raise InvalidInput(f"{path}: a {suffix} animation holds its own reference mesh; "
                           "a reference is only used with .pc2, .mdd and frame sequences")
    if suffix in USD_SUFFIXES:
        return read_usd(path, fps)
    return read_animation_npz(path, fps) if suffix == ".npz" else read_glb(path, fps)


def write_mesh(
    path: PathLike,
    mesh: Mesh,
    face_colors: np.ndarray | None = None,
    vertex_colors: np.ndarray | None = None,
) -> None:
    """Write a mesh atomically (a temporary file renamed into place).

    Parameters
    ----------
    path : .obj, .ply, .npz, .usd, .usda or .usdc file
    mesh : Mesh with (n, 3) vertices and (m, 3) faces
    face_colors : (m, 3) uint8 or [0, 1] float array, optional; PLY only
    vertex_colors : (n, 3) uint8 or [0, 1] float array, optional; PLY only

    Raises
    ------
    InvalidInput
        an unknown extension, colors for a format other than PLY, or an
        unusable mesh; nothing is written.
    """
    suffix = _suffix(path, MESH_WRITER_SUFFIXES, "write meshes as")
    if suffix == ".ply":
        write_ply(path, mesh, face_colors, vertex_colors)
    elif face_colors is not None or vertex_colors is not None:
        raise InvalidInput(f"{path}: not written: per-face and per-vertex colors need a .ply file")
    elif suffix == ".obj":
        write_obj(path, mesh)
    elif suffix in USD_SUFFIXES:
        write_usd_mesh(path, mesh)
    else:
        write_mesh_npz(path, mesh)


MESH_WRITER_SUFFIXES = (".obj", ".ply", ".npz", *USD_SUFFIXES)


def unwritable_animation(path: PathLike) -> str | None:
    """Why no animation writer takes ``path`` (by its extension), or None when one does."""
    if is_sequence_path(path) or Path(path).suffix.lower() in ANIMATION_WRITERS:
        return None
    return (f"cannot write animations as '{Path(path).suffix or 'no extension'}' files (known: "
            f"{', '.join(ANIMATION_WRITERS)}, or a folder or frame_####.obj pattern)")


def unwritable_mesh(path: PathLike) -> str | None:
    """Why no mesh writer takes ``path`` (by its extension), or None when one does."""
    if Path(path).suffix.lower() in MESH_WRITER_SUFFIXES:
        return None
    return (f"cannot write meshes as '{Path(path).suffix or 'no extension'}' files (known: "
            f"{', '.join(MESH_WRITER_SUFFIXES)})")


def write_animation(path: PathLike, animation: Animation) -> None:
    """Write an animation atomically, choosing the format by extension.

    Parameters
    ----------
    path : .npz, .pc2, .mdd, .glb, .usd, .usda or .usdc file; or a folder or frame pattern
        (``out/frame_####.obj``, ``out/frame_####.ply``) for a sequence of mesh
        files plus ``frame_reference.obj`` (see :mod:`.sequence`)
    animation : Animation with (k, n, 3) frames

    Raises
    ------
    InvalidInput
        an unknown extension or an unusable animation; nothing is written.
    """
    if is_sequence_path(path):
        write_sequence(path, animation)
        return
    ANIMATION_WRITERS[_suffix(path, ANIMATION_WRITERS, "write animations as")](path, animation)
