"""Reading and writing meshes, animations and markers: plain functions, no engine imports.

The five entry points choose the format by extension (see :mod:`.dispatch`
for the table); each format also has its own module with its reader and
writer. All readers raise :class:`~animsynth.nodes.kernels.errors.InvalidInput` with
a message naming the file and the line (text formats) or header field
(binary formats); header counts are compared with the file's size before
anything is allocated. All writers write to a temporary file in the
destination's folder and rename it into place, so no partial file is left.

Coordinates are written as float32 whenever float32 holds the shape (what
PC2, MDD and glTF require, and what the published NPZ files use), that is
when rounding moves no vertex by more than 16 float32 epsilons of the mesh's
bounding-box diagonal. A mesh far from the origin is written as float64 by the
NPZ, PLY and OBJ writers, around its center plus a float64 node translation by
the glTF writer, and as float32 with a
:class:`~animsynth.nodes.formats.common.PrecisionWarning` by the PC2 and MDD
writers, which have no other type. OBJ prints float32 values with 9
significant digits (they read back as the same float32 values) and float64
values with 17 (they read back exactly). The rule is in :mod:`.common`.

Examples
--------
>>> from animsynth.nodes.formats import read_animation, write_animation
>>> gallop = read_animation("horse-gallop.npz")                  # doctest: +SKIP
>>> write_animation("out/gallop.glb", gallop)                     # doctest: +SKIP
>>> write_animation("out/frames/gallop_####.obj", gallop)         # doctest: +SKIP
"""

from animsynth.nodes.formats.dispatch import (
    read_animation,
    read_markers,
    read_mesh,
    unwritable_animation,
    unwritable_mesh,
    write_animation,
    write_mesh,
)

__all__ = ["read_animation", "read_markers", "read_mesh", "unwritable_animation", "unwritable_mesh",
           "write_animation", "write_mesh"]
