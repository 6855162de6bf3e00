"""Animations as sequences of mesh files (OBJ or PLY), one file a frame.

Reading: the frames are the mesh files of a folder, of a glob pattern
(``walk/*.obj``), or of a frame pattern whose run of ``#`` stands for the
frame number (``walk/frame_####.obj`` matches ``frame_7.obj`` and
``frame_0012.obj``), sorted naturally (``frame2`` before ``frame10``). The
reference mesh is, in this order: the ``reference`` argument (a Mesh, or a
file, which is then not also taken as a frame); the one candidate file whose
name without extension ends with ``reference`` (as Sumner's
``horse-reference.obj``, or the ``frame_reference.obj`` that
:func:`write_sequence` writes); else the first frame. Every frame must have
the reference's vertex count and faces.

Writing: ``write_sequence("walk/frame_####.obj", animation)`` writes
``frame_0000.obj`` ... (0-based, zero-padded to the run's width, wider if
needed) and ``frame_reference.obj``; a folder means ``folder/frame_####.obj``.
Files are staged in a hidden folder and moved into place only once all are
written. Frame files of the same pattern left over from a longer earlier
sequence are removed, so that reading the pattern back gives this animation.
"""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from animsynth.nodes.formats.atomic import staging_folder
from animsynth.nodes.formats.common import PathLike, check_animation_to_write
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh

MESH_SUFFIXES = (".obj", ".ply")
_GLOB_CHARS = re.compile(r"[*?\[]")
_FRAME_RUN = re.compile(r"#+")
_REFERENCE = "reference"
MeshReader = Callable[[PathLike], Mesh]


def is_sequence_path(path: PathLike) -> bool:
    """Whether a path names a frame sequence: a folder, a glob or a ``#`` frame pattern."""
    text = os.fspath(path)
    name = os.path.basename(text)
    return (Path(text).is_dir() or text.endswith(("/", os.sep))
            or bool(_GLOB_CHARS.search(text)) or "#" in name)


def read_sequence(
    path: PathLike, reference: Mesh | PathLike | None = None, fps: float | None = None
) -> Animation:
    """Read an animation from a folder, glob or ``#`` pattern of OBJ/PLY frame files.

    Parameters
    ----------
    path : folder, glob pattern or frame pattern (see the module docstring)
    reference : Mesh or mesh file, optional, the rest pose (see the module docstring)
    fps : float, optional, playback rate (default 24)

    Returns
    -------
    Animation with one frame per file, in natural order

    Raises
    ------
    InvalidInput
        no frame files, or a file naming itself whose vertex count or faces
        differ from the reference's.
    """
    from animsynth.nodes.formats.dispatch import read_mesh  # dispatch imports this module

    candidates = _candidates(path)
    reference_mesh, reference_file = _reference(candidates, reference, read_mesh)
    # A file named as a reference is the rest pose, never a frame, even when another
    # reference was given.
    files = [f for f in candidates
             if f != reference_file and not f.stem.lower().endswith(_REFERENCE)]
    if not files:
        raise InvalidInput(f"{path}: no frame files ({', '.join(MESH_SUFFIXES)}) found")
    if reference_mesh is None:
        reference_mesh = read_mesh(files[0])
    frames = np.stack([_frame(file, reference_mesh, read_mesh) for file in files])
    return Animation(reference_mesh, frames, 24.0 if fps is None else fps)


def _candidates(path: PathLike) -> list[Path]:
    """The mesh files a sequence path names, naturally sorted, resolved."""
    text = os.fspath(path)
    folder, name = os.path.split(text)
    if Path(text).is_dir():
        found = [p for p in Path(text).iterdir() if p.suffix.lower() in MESH_SUFFIXES]
    elif "#" in name:
        parent, pattern = Path(folder or "."), _frame_regex(name)
        found = [p for p in parent.iterdir() if pattern.fullmatch(p.name)] if parent.is_dir() else []
    else:
        found = [Path(p) for p in glob.glob(text) if Path(p).suffix.lower() in MESH_SUFFIXES]
    return sorted((p.resolve() for p in found if p.is_file()), key=natural_key)


def _frame_regex(name: str) -> re.Pattern:
    """Regex for a ``#`` pattern's frame files and its reference file."""
    prefix, _, suffix = _split_pattern(name)
    return re.compile(re.escape(prefix) + rf"(\d+|{_REFERENCE})" + re.escape(suffix),
                      re.IGNORECASE)


def _split_pattern(name: str) -> tuple[str, int, str]:
    """``frame_####.obj`` -> ("frame_", 4, ".obj"); exactly one ``#`` run is allowed."""
    runs = list(_FRAME_RUN.finditer(name))
    if len(runs) != 1:
        raise InvalidInput(f"{name}: a frame pattern needs exactly one run of '#' "
                           "for the frame number, as in frame_####.obj")
    run = runs[0]
    return name[: run.start()], run.end() - run.start(), name[run.end() :]


def natural_key(path: PathLike) -> list:
    """Sort key that orders embedded numbers by value: frame2 before frame10."""
    parts = re.split(r"(\d+)", os.fspath(path))
    return [(0, int(p), "") if p.isdigit() else (1, 0, p) for p in parts]


def _reference(
    candidates: list[Path], reference: Mesh | PathLike | None, read_mesh: MeshReader
) -> tuple[Mesh | None, Path | None]:
    """The reference mesh (None: use the first frame) and the candidate file it came from."""
    if isinstance(reference, Mesh):
        return reference, None
    if reference is not None:
        return read_mesh(reference), Path(reference).resolve()
    named = [p for p in candidates if p.stem.lower().endswith(_REFERENCE)]
    if len(named) == 1:
        return read_mesh(named[0]), named[0]
    return None, None


def _frame(file: Path, reference: Mesh, read_mesh: MeshReader) -> np.ndarray:
    """(n, 3) positions of one frame file, checked against the reference's connectivity."""
    mesh = read_mesh(file)
    if mesh.n_vertices != reference.n_vertices:
        raise InvalidInput(f"{file}: frame has {mesh.n_vertices} vertices, the reference has "
                           f"{reference.n_vertices}")
    if not np.array_equal(mesh.faces, reference.faces):
        raise InvalidInput(f"{file}: frame's faces differ from the reference's "
                           "(a sequence must share one connectivity)")
    return mesh.vertices


def _layout(path: PathLike) -> tuple[Path, str, int, str]:
    """Folder, file name prefix, frame number width and suffix of a sequence to write.

    Parameters
    ----------
    path : a folder (meaning ``folder/frame_####.obj``) or a frame pattern

    Returns
    -------
    folder, prefix, width, suffix: frame i is ``folder / f"{prefix}{i:0{width}d}{suffix}"``
    """
    text = os.fspath(path)
    if Path(text).is_dir() or text.endswith(("/", os.sep)):
        folder, name = Path(text), "frame_####.obj"
    else:
        folder, name = Path(os.path.dirname(text) or "."), os.path.basename(text)
    prefix, width, suffix = _split_pattern(name)
    if suffix.lower() not in MESH_SUFFIXES:
        raise InvalidInput(f"{path}: a frame sequence is written as "
                           f"{' or '.join(MESH_SUFFIXES)} files, not '{suffix}'")
    return folder, prefix, width, suffix


def sequence_footprint(path: PathLike) -> tuple[list[str], str, str]:
    """The files writing a sequence at ``path`` touches, for checking it against inputs.

    Parameters
    ----------
    path : a folder or a frame pattern (see :func:`write_sequence`), absolute

    Returns
    -------
    paths : list of str, files it creates: its first two frames, its reference and a
        file of its staging folder
    folder : str, where it writes
    replaces : str, a regular expression fullmatching the absolute paths it may
        overwrite or delete (any frame of the pattern, and its reference)
    """
    folder, prefix, width, suffix = _layout(path)
    folder = folder.resolve()
    names = [f"{prefix}{i:0{width}d}{suffix}" for i in (0, 1)] + [f"{prefix}{_REFERENCE}{suffix}"]
    paths = [str(folder / name) for name in names] + [str(folder / ".animsynth-staging-" / names[0])]
    replaces = (re.escape(str(folder) + os.sep) + re.escape(prefix)
                + rf"(\d+|{_REFERENCE})" + re.escape(suffix))
    return paths, str(folder), replaces


def write_sequence(path: PathLike, animation: Animation) -> None:
    """Write an animation as one mesh file per frame plus the reference mesh.

    Parameters
    ----------
    path : a folder or a frame pattern such as ``out/frame_####.obj`` (or ``.ply``)
    animation : Animation with (k, n, 3) frames

    Raises
    ------
    InvalidInput
        a pattern without exactly one ``#`` run or with another suffix, an
        unusable reference or non-finite frames; nothing is written.
    """
    from animsynth.nodes.formats.dispatch import write_mesh  # dispatch imports this module

    folder, prefix, width, suffix = _layout(path)
    check_animation_to_write(path, animation)
    frames = [f"{prefix}{i:0{width}d}{suffix}" for i in range(animation.n_frames)]
    reference = f"{prefix}{_REFERENCE}{suffix}"
    faces = animation.reference.faces
    with staging_folder(folder) as staging:
        write_mesh(staging / reference, animation.reference)
        for name, positions in zip(frames, animation.frames):
            write_mesh(staging / name, Mesh(positions, faces))
        for name in [reference, *frames]:
            os.replace(staging / name, folder / name)
    _remove_stale_frames(folder, prefix, suffix, keep=set(frames))


def _remove_stale_frames(folder: Path, prefix: str, suffix: str, keep: set[str]) -> None:
    """Delete frame files of the pattern ``prefix<digits>suffix`` whose names are not in keep."""
    pattern = re.compile(re.escape(prefix) + r"\d+" + re.escape(suffix))
    for file in folder.iterdir():
        if file.name not in keep and pattern.fullmatch(file.name):
            file.unlink(missing_ok=True)
