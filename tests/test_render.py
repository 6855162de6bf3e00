"""Pictures: heat maps, partitions, pairs, filmstrips and GIFs, ray cast through open3d.

The renderer is checked on shapes whose picture is known: a cube's front face
is a square whose corners the camera projects, a sphere's outline is a
circle of known radius, and the headlight makes a face as bright as the
cosine between its normal and the view.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from PIL import Image, ImageSequence

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import Graph, In, Node, Out, register
from animsynth.nodes import types
from animsynth.nodes.formats import write_animation, write_mesh
from animsynth.nodes.formats.images import palette_indices, write_movie, write_png
from animsynth.nodes.kernels import rendering as backend
from animsynth.nodes.kernels.camera import frame_points, project
from animsynth.nodes.kernels.legend import BAR_STRIP, LEGEND_STRIP, LINE
from animsynth.nodes.kernels.mesh import Animation, Mesh, face_centroids
from animsynth.nodes.kernels.pictures import (
    GAP,
    GAP_COLOR,
    View,
    animation_panels,
    animation_pictures,
    field_picture,
    filmstrip_picture,
    pair_picture,
    partition_picture,
)
from animsynth.nodes.kernels.rendering import Panel
from animsynth.nodes.kernels.shading import (
    AMBIENT,
    CLAY,
    FLEXIBLE_GREY,
    blue_to_red,
    hsv_to_rgb,
    partition_colors,
)
from animsynth.nodes.steps.render import partition_labels
from animsynth.runtime import Session

FRONT = View(160, 120, azimuth=0.0, elevation=0.0)  # +X is to the right of the picture


def uv_sphere(rings: int = 12, segments: int = 24, radius: float = 1.0) -> Mesh:
    """A closed sphere around the origin, faces counter-clockwise seen from outside."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    body = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    vertices = radius * np.vstack([[0, 1, 0], body, [0, -1, 0]])
    ring = lambda r, s: 1 + r * segments + s % segments  # noqa: E731
    s = np.arange(segments)
    faces = [np.stack([np.zeros_like(s), ring(0, s + 1), ring(0, s)], 1)]
    for r in range(rings - 2):
        faces.append(np.stack([ring(r, s), ring(r, s + 1), ring(r + 1, s + 1)], 1))
        faces.append(np.stack([ring(r, s), ring(r + 1, s + 1), ring(r + 1, s)], 1))
    bottom = len(vertices) - 1
    faces.append(np.stack([np.full_like(s, bottom), ring(rings - 2, s), ring(rings - 2, s + 1)], 1))
    return Mesh(vertices, np.concatenate(faces))


def rolling_ball(k: int = 6) -> Animation:
    """The sphere moving along +X and squashing: frames differ and their boxes differ."""
    sphere = uv_sphere()
    t = np.linspace(0, 1, k)[:, None, None]
    frames = sphere.vertices[None] * [1.0, 1.0, 1.0] * (1 - 0.3 * t * [0, 1, 0]) + t * [3.0, 0, 0]
    return Animation(sphere, frames, fps=12)


def x_halves(mesh: Mesh) -> np.ndarray:
    """(m,) field: 0 on faces left of x = 0, 1 on the right."""
    return (face_centroids(mesh.vertices, mesh.faces)[:, 0] > 0).astype(float)


def foreground(image: np.ndarray) -> np.ndarray:
    """(h, w) bool: pixels that are not (near) white background."""
    return image.min(axis=2) < 245


def blue(image: np.ndarray) -> np.ndarray:
    r, g, b = np.moveaxis(image.astype(int), 2, 0)
    return (b > 100) & (b > 2 * np.maximum(r, g))


def red(image: np.ndarray) -> np.ndarray:
    r, g, b = np.moveaxis(image.astype(int), 2, 0)
    return (r > 100) & (r > 2 * np.maximum(g, b))


def assert_picture(image: np.ndarray, shape: tuple[int, int]) -> None:
    """The image has the given (height, width), shows something, and not only that."""
    assert image.shape == (*shape, 3) and image.dtype == np.uint8
    assert image.std() > 10
    assert 0.05 < foreground(image).mean() < 0.95


def test_heat_map_is_blue_where_the_field_is_0_and_red_where_it_is_1():
    sphere = uv_sphere(24, 48)
    rendered = field_picture(sphere, x_halves(sphere), FRONT)
    image = rendered.images[0]
    assert_picture(image, (120, 160))
    assert rendered.renderer.startswith("open3d") and "RaycastingScene" in rendered.renderer
    half = image.shape[1] // 2
    left, right = image[:, :half], image[:, half:]
    assert blue(left).sum() > 0.9 * foreground(left).sum() > 0
    assert red(right).sum() > 0.9 * foreground(right).sum() > 0
    assert not red(left).any() and not blue(right).any()


def test_heat_map_range_maps_low_to_blue_and_high_to_red():
    sphere = uv_sphere()
    image = field_picture(sphere, 10 + 5 * x_halves(sphere), FRONT, low=10, high=15).images[0]
    assert blue(image[:, :80]).any() and red(image[:, 80:]).any()


def test_bad_fields_are_rejected_with_a_message():
    sphere = uv_sphere()
    with pytest.raises(ValueError, match="one value per face"):
        field_picture(sphere, np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        field_picture(sphere, np.full(sphere.n_faces, np.nan))


def test_png_names_its_renderer_and_is_written_atomically(tmp_path):
    sphere = uv_sphere()
    rendered = field_picture(sphere, x_halves(sphere), FRONT)
    path = tmp_path / "out" / "heat.png"
    write_png(path, rendered.images[0], rendered.renderer)
    with Image.open(path) as png:
        assert png.size == (160, 120)
        assert png.text["Renderer"] == backend.renderer_name()
    assert [p.name for p in path.parent.iterdir()] == ["heat.png"]  # no temporary left


def test_partition_gives_parts_distinct_colours_and_fades_the_unselected():
    sphere = uv_sphere()
    centroids = face_centroids(sphere.vertices, sphere.faces)
    labels = (centroids[:, 0] > 0).astype(int) + 2 * (centroids[:, 1] > 0)  # four quadrants
    selected = labels == 3  # upper right
    image = partition_picture(sphere, labels, selected=selected, view=FRONT).images[0]
    assert_picture(image, (120, 160))
    quadrants = [image[10:55, 15:75], image[10:55, 85:145], image[65:110, 15:75],
                 image[65:110, 85:145]]  # upper left, upper right, lower left, lower right
    saturation = [np.mean(q.max(axis=2) - q.min(axis=2)) for q in quadrants]
    assert saturation[1] > 2 * max(saturation[0], saturation[2], saturation[3])
    unselected_means = [q[foreground(q)].mean(axis=0) for q in (quadrants[0], quadrants[2],
                                                              quadrants[3])]
    assert min(np.abs(a - b).max() for i, a in enumerate(unselected_means)
               for b in unselected_means[i + 1:]) > 8  # three faded parts, three colours


def test_partition_flexible_faces_are_grey():
    sphere = uv_sphere()
    labels = np.where(x_halves(sphere) > 0, -1, 0)  # right half flexible
    image = partition_picture(sphere, labels, view=FRONT).images[0]
    right = image[20:100, 90:140].astype(int)
    assert np.ptp(right, axis=2).max() < 6  # R = G = B: grey
    left = image[20:100, 20:70].astype(int)
    assert np.ptp(left, axis=2).mean() > 40


def test_partition_forms_are_all_accepted():
    class Parts:  # the project's Partition: parts, -1 flexible
        parts = np.array([0, 0, -1, 1])

    class Labelled:  # labels with a stiff flag per label
        labels = np.array([0, 0, 1, 2])
        stiff = np.array([True, False, True])

    np.testing.assert_array_equal(partition_labels(np.array([3, 1]), 2)[0], [3, 1])
    labels, stiff = partition_labels(Parts(), 4)
    np.testing.assert_array_equal(labels, [0, 0, -1, 1]) and stiff is None
    labels, stiff = partition_labels(Labelled(), 4)
    np.testing.assert_array_equal(stiff, [True, True, False, True])
    with pytest.raises(ValueError, match="integer labels"):
        partition_labels(np.array([0.5, 1.5]), 2)


def test_pair_shows_both_meshes_side_by_side_at_one_scale():
    small, large = uv_sphere(radius=1.0), uv_sphere(radius=2.0)
    image = pair_picture(small, large, View(200, 150)).images[0]
    assert_picture(image, (150, 2 * 200 + GAP))
    left, right = foreground(image[:, :200]), foreground(image[:, 200 + GAP:])
    assert 3 < right.sum() / left.sum() < 5  # twice the radius, four times the area
    assert (image[:, 200:200 + GAP] == GAP_COLOR).all()
    each = pair_picture(small, large, View(200, 150), shared_camera=False).images[0]
    assert abs(foreground(each[:, :200]).sum() / foreground(each[:, 200 + GAP:]).sum() - 1) < 0.05


def test_filmstrip_has_n_panels_from_first_to_last_frame_with_one_camera():
    animation = rolling_ball(k=7)
    image = filmstrip_picture(animation, 4, View(120, 90)).images[0]
    assert_picture(image, (90, 4 * 120 + 3 * GAP))
    panels = [image[:, i * (120 + GAP):i * (120 + GAP) + 120] for i in range(4)]
    for i in range(1, 4):
        assert (image[:, i * (120 + GAP) - GAP:i * (120 + GAP)] == GAP_COLOR).all()
    centres = [np.mean(np.nonzero(foreground(p[15:]))[1]) for p in panels]  # below the caption
    assert np.all(np.diff(centres) > 5)  # the ball moves right: one camera for all frames
    for panel in panels:  # the camera frames every frame: nothing touches the border
        mask = foreground(panel[15:])
        assert mask.any() and not mask[:, [0, -1]].any() and not mask[-1].any()


def test_filmstrip_grid_leaves_the_last_cells_white():
    image = filmstrip_picture(rolling_ball(k=5), 5, View(60, 40), columns=3).images[0]
    assert image.shape == (2 * 40 + GAP, 3 * 60 + 2 * GAP, 3)
    assert (image[40 + GAP:, 2 * (60 + GAP):] == 255).all()


def test_gif_has_a_frame_per_animation_frame_and_loops(tmp_path):
    animation = rolling_ball(k=6)
    rendered = animation_pictures(animation, View(80, 60))
    write_movie(tmp_path / "ball.gif", rendered.images, animation.fps, rendered.renderer)
    with Image.open(tmp_path / "ball.gif") as gif:
        assert gif.n_frames == 6 and gif.size == (80, 60)
        assert gif.info["loop"] == 0 and abs(gif.info["duration"] - 1000 / 12) < 10
        assert b"RaycastingScene" in gif.info["comment"]
    every_other = animation_pictures(animation, View(80, 60), step=2)
    assert len(every_other.images) == 3


def test_gif_frames_decode_to_the_drawn_frames_within_a_few_levels(tmp_path):
    animation = rolling_ball(k=6)
    rendered = animation_pictures(animation, View(160, 120))
    write_movie(tmp_path / "ball.gif", rendered.images, animation.fps, rendered.renderer)
    with Image.open(tmp_path / "ball.gif") as gif:
        decoded = [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(gif)]
    error = np.abs(np.stack(decoded).astype(int) - np.stack(rendered.images)).max(axis=-1)
    # One palette for the movie: the shading's few hundred colours lose a level or two.
    assert error.mean() < 0.2 and np.percentile(error, 99.9) <= 4 and error.max() <= 16


def test_a_movie_of_at_most_256_colours_is_stored_exactly(tmp_path):
    rng = np.random.default_rng(3)
    colours = rng.integers(0, 256, (200, 3), dtype=np.uint8)
    frames = [colours[rng.integers(0, 200, (30, 40))] for _ in range(5)]
    write_movie(tmp_path / "noise.gif", frames, 10, "test")
    with Image.open(tmp_path / "noise.gif") as gif:
        decoded = [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(gif)]
    np.testing.assert_array_equal(np.stack(decoded), np.stack(frames))


def test_every_pixel_takes_its_nearest_palette_colour():
    palette = np.array([[0, 0, 0], [255, 255, 255], [255, 0, 0]], dtype=np.uint8)
    image = np.array([[[10, 10, 10], [250, 240, 245], [200, 30, 20], [120, 0, 0], [140, 0, 0]]],
                     dtype=np.uint8)
    (indices,) = palette_indices([image], palette)
    np.testing.assert_array_equal(indices, [[0, 1, 2, 0, 2]])


def test_drawing_panels_in_parallel_gives_the_bytes_of_drawing_them_one_by_one():
    animation = rolling_ball(k=7)
    panels = animation_panels(animation, np.arange(7), View(120, 90))
    serial = backend.render_panels(panels, workers=1).images
    parallel = backend.render_panels(panels, workers=3).images
    alone = [backend.render_panel(panel) for panel in panels]  # rays not shared by the panels
    assert not np.array_equal(serial[0], serial[-1])  # the frames differ: the test means something
    for one, other, third in zip(serial, parallel, alone):
        np.testing.assert_array_equal(one, other)
        np.testing.assert_array_equal(one, third)


def test_movie_needs_a_known_extension(tmp_path):
    with pytest.raises(ValueError, match="use .gif or .mp4"):
        write_movie(tmp_path / "ball.avi", [np.zeros((8, 8, 3), np.uint8)], 12, "x")
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(importlib.util.find_spec("imageio_ffmpeg") is None,
                    reason="imageio-ffmpeg is not installed")
def test_mp4_is_written_when_imageio_ffmpeg_is_there(tmp_path):
    rendered = animation_pictures(rolling_ball(k=4), View(81, 61))  # odd sizes get padded
    write_movie(tmp_path / "ball.mp4", rendered.images, 12, rendered.renderer)
    assert (tmp_path / "ball.mp4").stat().st_size > 1000
    assert [p.name for p in tmp_path.iterdir()] == ["ball.mp4"]


def test_framing_fits_every_point_and_does_not_depend_on_units():
    animation = rolling_ball()
    camera = frame_points(animation.frames, 160, 120)
    pixels, depth = project(camera, animation.frames)
    assert (depth > camera.near).all() and (depth < camera.far).all()
    assert (pixels >= 0).all() and (pixels[..., 0] <= 160).all() and (pixels[..., 1] <= 120).all()
    # The picture is filled: the points reach close to two opposite borders.
    margin = np.minimum(pixels.min(axis=(0, 1)), [160, 120] - pixels.max(axis=(0, 1)))
    assert margin.min() < 6
    scaled = frame_points(animation.frames * 1000, 160, 120)
    np.testing.assert_allclose(project(scaled, animation.frames * 1000)[0], pixels, atol=1e-6)


def test_scaled_mesh_gives_the_same_picture():
    sphere = uv_sphere()
    big = Mesh(sphere.vertices * 1000 + 5000, sphere.faces)
    small_image = field_picture(sphere, x_halves(sphere), FRONT).images[0].astype(int)
    big_image = field_picture(big, x_halves(sphere), FRONT).images[0].astype(int)
    assert np.abs(small_image - big_image).max() <= 1


def test_hsv_primaries():
    np.testing.assert_allclose(hsv_to_rgb(np.array([[0, 1, 1], [1 / 3, 1, 1], [2 / 3, 1, 0.5]])),
                               [[1, 0, 0], [0, 1, 0], [0, 0, 0.5]], atol=1e-12)


@register
class Halves(Node):
    """Test source: 0 on the left half of a mesh, 1 on the right."""

    type_id = "test_render_halves"
    inputs = {"mesh": In(types.Mesh)}
    outputs = {"field": Out(types.FaceField), "labels": Out(types.Any),
               "selection": Out(types.Selection)}

    def compute(self, ctx, mesh):
        field = x_halves(mesh)
        return {"field": field, "labels": field.astype(np.int64), "selection": field > 0}


def test_picture_nodes_run_in_a_graph_and_rerun_from_cache(tmp_path):
    animation = rolling_ball(k=5)
    write_animation(tmp_path / "ball.npz", animation)
    write_mesh(tmp_path / "big.obj", uv_sphere(radius=2.0))
    g = Graph(tmp_path)
    ball = g.add("ball", "load_animation", path="ball.npz")
    big = g.add("big", "load_mesh", path="big.obj")
    halves = g.add("halves", "test_render_halves", mesh=ball["mesh"])
    grads = g.add("grads", "gradients", animation=ball)
    flex = g.add("flex", "indicator", mesh=ball["mesh"], gradients=grads)
    small = dict(width=64, height=48)
    g.add("heat", "render_field", mesh=ball["mesh"], field=halves["field"], path="p/heat.png",
          **small)
    g.add("flexibility", "render_field", mesh=ball["mesh"], field=flex, path="p/flex.png", **small)
    g.add("parts", "render_partition", mesh=ball["mesh"], partition=halves["labels"],
          selection=halves["selection"], path="p/parts.png", shading="flat", **small)
    g.add("pair", "render_pair", left=ball["mesh"], right=big, path="p/pair.png", **small)
    g.add("strip", "render_filmstrip", animation=ball, frames=3, path="p/strip.png", **small)
    g.add("gif", "render_animation", animation=ball, path="p/ball.gif", azimuth=-30.0, **small)
    session = Session(g, cache_dir=False)
    result = session.run()
    assert result.ok, result.failures
    sizes = {"heat": (64, 48), "flexibility": (64, 48), "parts": (64, 48),
             "pair": (2 * 64 + GAP, 48), "strip": (3 * 64 + 2 * GAP, 48), "gif": (64, 48)}
    for node, size in sizes.items():
        with Image.open(result[node]) as picture:
            assert picture.size == size
    with Image.open(result["gif"]) as gif:
        assert gif.n_frames == 5
    again = session.run()
    assert {again.statuses[n] for n in sizes} == {"cached"}


# -- the ray-cast renderer on shapes whose picture is known ------------------------------

def unit_cube() -> Mesh:
    """The cube [-0.5, 0.5]^3, two counter-clockwise triangles a side, seen from outside."""
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return Mesh(corners, np.array(faces))


def panel_of(mesh: Mesh, view: View, smooth: bool = False) -> np.ndarray:
    camera = view.camera(mesh.vertices)
    return backend.render_panel(Panel(mesh.vertices, mesh.faces, camera, face_colors=CLAY,
                                      smooth=smooth)), camera


def pixel_centres(shape: tuple[int, int]) -> np.ndarray:
    ys, xs = np.mgrid[0:shape[0], 0:shape[1]]
    return np.stack([xs + 0.5, ys + 0.5], axis=-1)


def test_a_cube_seen_from_the_front_is_the_square_its_front_corners_project_to():
    cube = unit_cube()
    image, camera = panel_of(cube, View(200, 150, azimuth=0.0, elevation=0.0))
    front = cube.vertices[cube.vertices[:, 2] > 0]
    square, _ = project(camera, front)
    low, high = square.min(axis=0), square.max(axis=0)
    centres = pixel_centres(image.shape[:2])
    inside = np.all((centres > low + 1) & (centres < high - 1), axis=-1)
    outside = np.any((centres < low - 1) | (centres > high + 1), axis=-1)
    assert foreground(image)[inside].all() and not foreground(image)[outside].any()
    # Lit head-on, the middle of the face has the face's own colour.
    middle = image[int((low[1] + high[1]) / 2), int((low[0] + high[0]) / 2)]
    np.testing.assert_allclose(middle, CLAY * 255, atol=2)


def test_each_face_of_a_cube_is_as_bright_as_the_headlight_makes_it():
    cube = unit_cube()
    image, camera = panel_of(cube, View(300, 240, azimuth=30.0, elevation=20.0))
    for normal in ([0, 0, 1], [1, 0, 0], [0, 1, 0]):  # front, right, top: all three in view
        centre = 0.5 * np.array(normal, float)
        (x, y), _ = project(camera, centre)
        facing = abs(np.dot(normal, camera.eye - centre)) / np.linalg.norm(camera.eye - centre)
        expected = CLAY * 255 * (AMBIENT + (1 - AMBIENT) * facing)
        np.testing.assert_allclose(image[int(y), int(x)], expected, atol=4)


def test_a_sphere_has_a_round_outline_and_darkens_towards_it():
    sphere = uv_sphere(48, 96)
    image, camera = panel_of(sphere, View(200, 200, azimuth=0.0, elevation=0.0), smooth=True)
    distance = np.linalg.norm(camera.eye)
    focal = 0.5 * camera.height / np.tan(np.radians(camera.fov) / 2)
    radius = focal * np.tan(np.arcsin(1.0 / distance))  # the outline's radius, in pixels
    (centre,), _ = project(camera, np.zeros((1, 3)))
    apart = np.linalg.norm(pixel_centres(image.shape[:2]) - centre, axis=-1)
    assert foreground(image)[apart < radius - 1.5].all()
    assert not foreground(image)[apart > radius + 1].any()
    grey = image.astype(float).mean(axis=2)
    middle = grey[apart < 0.1 * radius].mean()
    rim = grey[(apart > 0.93 * radius) & (apart < 0.97 * radius)].mean()
    assert middle == pytest.approx(CLAY.mean() * 255, abs=2) and rim < 0.8 * middle


def test_edges_are_antialiased_and_interiors_are_not_resampled():
    cube = unit_cube()
    image, _ = panel_of(cube, View(200, 150, azimuth=20.0, elevation=10.0))
    grey = image.astype(float).mean(axis=2)
    between = (grey > 0.5 * CLAY.mean() * 255) & (grey < 250) & (image.min(axis=2) > 200)
    assert between.sum() > 20  # silhouette pixels take a share of background and cube


def test_hits_are_exact_in_any_units():
    sphere = uv_sphere()
    small = field_picture(sphere, x_halves(sphere), FRONT).images[0].astype(int)
    for scale, offset in ((1e-6, 0.0), (1e6, 3e7)):
        moved = Mesh(sphere.vertices * scale + offset, sphere.faces)
        other = field_picture(moved, x_halves(sphere), FRONT).images[0].astype(int)
        assert np.abs(small - other).max() <= 2


def test_ambient_occlusion_darkens_a_face_beside_a_wall_only():
    # A floor square with a wall standing on its left half: the floor near the wall darkens.
    n = 20
    xs, zs = np.meshgrid(np.linspace(-1, 1, n + 1), np.linspace(-1, 1, n + 1), indexing="ij")
    grid = np.column_stack([xs.ravel(), np.zeros(xs.size), zs.ravel()])
    quads = [(i * (n + 1) + j, i * (n + 1) + j + 1, (i + 1) * (n + 1) + j + 1, (i + 1) * (n + 1) + j)
             for i in range(n) for j in range(n)]
    faces = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    wall = np.array([[-1, 0, 0], [-1, 1, 0], [-1, 1, 1], [-1, 0, 1]], float) + [0.02, 0, 0]
    vertices = np.vstack([grid, wall])
    w = len(grid)
    faces = np.vstack([faces, [[w, w + 1, w + 2], [w, w + 2, w + 3]]])
    from animsynth.nodes.kernels.mesh import vertex_normals
    from animsynth.nodes.kernels.raycast import Scene
    from animsynth.nodes.kernels.shading import ambient_occlusion

    seen = ambient_occlusion(Scene(vertices, faces), vertices, vertex_normals(vertices, faces))
    near_wall = (np.abs(grid[:, 0] + 0.9) < 0.06) & (grid[:, 2] > 0.2) & (grid[:, 2] < 0.8)
    far_away = grid[:, 0] > 0.5
    assert seen[:w][near_wall].max() < 0.9 and (seen[:w][far_away] == 1).all()


# -- what makes pictures readable -------------------------------------------------------

def test_a_large_heat_map_has_a_colour_bar_from_low_to_high():
    sphere = uv_sphere()
    image = field_picture(sphere, x_halves(sphere), View(400, 300), low=2.0, high=7.0).images[0]
    assert image.shape == (300, 400, 3)
    strip = image[:, -BAR_STRIP:].astype(int)
    column = strip[26:-12, 14]  # down the middle of the bar: red at the top, blue at the bottom
    np.testing.assert_allclose(column[0], blue_to_red(np.array([1.0]))[0] * 255, atol=12)
    np.testing.assert_allclose(column[-1], blue_to_red(np.array([0.0]))[0] * 255, atol=12)
    assert (strip[:, 30:] < 160).any()  # the tick values are written beside it
    assert not foreground(image[:, -BAR_STRIP - 4:-BAR_STRIP]).any()  # no mesh under the bar


def test_a_large_partition_picture_lists_its_parts_in_their_colours():
    sphere = uv_sphere()
    centroids = face_centroids(sphere.vertices, sphere.faces)
    labels = np.where(centroids[:, 0] > 0.3, 0, np.where(centroids[:, 1] > 0, 1, -1))
    image = partition_picture(sphere, labels, view=View(400, 300)).images[0]
    assert image.shape == (300, 400, 3)
    swatches = image[:, -LEGEND_STRIP:][8 + np.arange(3) * LINE + 5, 11].astype(int)
    colours = np.round(partition_colors(labels) * 255)
    largest = 0 if (labels == 0).sum() > (labels == 1).sum() else 1
    # Largest part first, then the other, then the flexible faces in grey.
    np.testing.assert_array_equal(swatches[0], colours[labels == largest][0])
    np.testing.assert_array_equal(swatches[1], colours[labels == 1 - largest][0])
    np.testing.assert_array_equal(swatches[2], np.round(FLEXIBLE_GREY * 255))


def test_a_large_pair_picture_names_its_halves():
    small, large = uv_sphere(radius=1.0), uv_sphere(radius=2.0)
    plain = pair_picture(small, large, View(200, 150)).images[0]
    named = pair_picture(small, large, View(300, 240)).images[0]
    assert (plain[:12, :60] == 255).all()
    assert (named[:16, :100] < 150).any() and (named[:16, 306:406] < 150).any()
