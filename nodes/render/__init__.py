"""Pictures rendered headless: heat maps, partitions, pairs, filmstrips, animated GIFs.

Importing this package registers the picture nodes (``render_field``,
``render_partition``, ``render_pair``, ``render_filmstrip``,
``render_animation``). The pieces, each a module:

- ``camera``: automatic framing of the points from azimuth and elevation;
- ``raycast``: open3d's RaycastingScene (Embree, CPU) in float32 about the
  mesh, with hit distances and barycentrics mapped back to its units;
- ``shading``: face colours (heat map, partition palette), the headlight and
  ambient occlusion;
- ``backend``: the renderer: a ray per pixel, shaded in numpy, more rays at edges;
- ``legend``: colour bars, legends and captions drawn with PIL;
- ``pictures``: the picture kernels and the PNG/GIF/MP4 writers;
- ``nodes``: the engine nodes around them.

Examples
--------
>>> from animsynth.nodes.render import View, field_picture, write_png   # doctest: +SKIP
>>> rendered = field_picture(mesh, flexibility, View(800, 600))          # doctest: +SKIP
>>> write_png("indicator.png", rendered.images[0], rendered.renderer)    # doctest: +SKIP
"""

from animsynth.nodes.render import nodes  # noqa: F401  (registers the node types)
from animsynth.nodes.render.backend import Panel, Rendered, render_panels
from animsynth.nodes.render.camera import Camera, frame_points, view_direction
from animsynth.nodes.render.pictures import (
    View,
    animation_pictures,
    field_picture,
    filmstrip_picture,
    pair_picture,
    partition_picture,
    write_gif,
    write_movie,
    write_png,
)

__all__ = [
    "Panel", "Rendered", "render_panels", "Camera", "frame_points",
    "view_direction", "View", "animation_pictures", "field_picture", "filmstrip_picture",
    "pair_picture", "partition_picture", "write_gif", "write_movie", "write_png",
]
