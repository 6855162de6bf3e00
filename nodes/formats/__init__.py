"""Reading and writing meshes, animations and markers: plain functions, no engine imports.

The five entry points choose the format by extension (see :mod:`.dispatch`
for the table); each format also has its own module with its reader and
writer. All readers raise :class:`~animsynth.nodes.errors.InvalidInput` with
a message naming the file and the line (text formats) or header field
(binary formats); header counts are compared with the file's size before
anything is allocated. All writers write to a temporary file in the
destination's folder and rename it into place, so no partial file is left.

Coordinates are written as float32 by every writer (what PC2, MDD and glTF
require, and what the published NPZ files use; OBJ is written with 9
significant digits, which reproduces float32 exactly).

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
