"""Pictures: heat maps, partitions, pairs, filmstrips and GIFs, with both renderers.

Most tests use the software renderer (the default: fast, always there); the
ones named ``open3d`` run the open3d worker and are skipped where open3d is not
installed. open3d's llvmpipe stalls on some coarse meshes here, so the mesh of
those tests is a finer sphere, on which it has never stalled.
"""

from __future__ import annotations

import importlib.util
import logging

import numpy as np
import pytest
from PIL import Image

import animsynth.nodes  # noqa: F401  (registers the loaders and the geometry nodes)
from animsynth.graph import Graph, In, Node, Out, register, types
from animsynth.nodes.formats import write_animation, write_mesh
from animsynth.nodes.mesh import Animation, Mesh, face_centroids
from animsynth.nodes.render import (
    RENDERER_ENV,
    View,
    animation_pictures,
    backend,
    field_picture,
    filmstrip_picture,
    frame_points,
    pair_picture,
    partition_picture,
    write_movie,
    write_png,
)
from animsynth.nodes.render.camera import project
from animsynth.nodes.render.nodes import partition_labels
from animsynth.nodes.render.pictures import GAP, GAP_COLOR
from animsynth.nodes.render.shading import hsv_to_rgb
from animsynth.runtime import Session

HAS_OPEN3D = importlib.util.find_spec("open3d") is not None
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


@pytest.fixture
def software(monkeypatch):
    monkeypatch.delenv(RENDERER_ENV, raising=False)  # the default


@pytest.fixture
def open3d(monkeypatch):
    if not HAS_OPEN3D:
        pytest.skip("open3d is not installed")
    monkeypatch.setenv(RENDERER_ENV, "open3d")
    monkeypatch.setattr(backend, "_open3d_failure", None)
    # The worker's time limit guards users against a stalled renderer; on a busy test
    # machine it must not turn a slow picture into a failed test.
    monkeypatch.setattr(backend, "WORKER_TIMEOUT", 900.0)


@pytest.mark.parametrize("renderer", ["software", "open3d"])
def test_heat_map_is_blue_where_the_field_is_0_and_red_where_it_is_1(renderer, request):
    request.getfixturevalue(renderer)
    sphere = uv_sphere(24, 48)
    rendered = field_picture(sphere, x_halves(sphere), FRONT)
    image = rendered.images[0]
    assert_picture(image, (120, 160))
    assert rendered.renderer.startswith(renderer)  # not a silent fall back
    half = image.shape[1] // 2
    left, right = image[:, :half], image[:, half:]
    assert blue(left).sum() > 0.9 * foreground(left).sum() > 0
    assert red(right).sum() > 0.9 * foreground(right).sum() > 0
    assert not red(left).any() and not blue(right).any()


def test_heat_map_range_maps_low_to_blue_and_high_to_red(software):
    sphere = uv_sphere()
    image = field_picture(sphere, 10 + 5 * x_halves(sphere), FRONT, low=10, high=15).images[0]
    assert blue(image[:, :80]).any() and red(image[:, 80:]).any()


def test_bad_fields_are_rejected_with_a_message(software):
    sphere = uv_sphere()
    with pytest.raises(ValueError, match="one value per face"):
        field_picture(sphere, np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        field_picture(sphere, np.full(sphere.n_faces, np.nan))


def test_open3d_and_software_pictures_agree_but_at_edges(open3d, monkeypatch):
    sphere = uv_sphere(24, 48)
    field = face_centroids(sphere.vertices, sphere.faces)[:, 1] * 0.5 + 0.5
    view = View(200, 150)
    drawn = field_picture(sphere, field, view).images[0].astype(int)
    monkeypatch.setenv(RENDERER_ENV, "software")
    reference = field_picture(sphere, field, view).images[0].astype(int)
    difference = np.abs(drawn - reference).max(axis=2)
    assert np.mean(difference > 24) < 0.03  # antialiased silhouette pixels only


def test_worker_failure_falls_back_to_software_and_says_so(monkeypatch, caplog):
    monkeypatch.setenv(RENDERER_ENV, "open3d")
    monkeypatch.setattr(backend, "_open3d_failure", None)
    monkeypatch.setattr(backend.importlib.util, "find_spec", lambda name: object())
    monkeypatch.setattr(backend.sys, "executable", "/bin/false")  # a worker that dies at once
    sphere = uv_sphere()
    with caplog.at_level(logging.WARNING, logger="animsynth.render"):
        rendered = field_picture(sphere, x_halves(sphere), FRONT)
    assert rendered.renderer == backend.SOFTWARE
    assert "software renderer" in caplog.text and "exited with code 1" in caplog.text
    assert backend._open3d_failure is not None  # not tried again in this process
    assert field_picture(sphere, x_halves(sphere), FRONT).renderer == backend.SOFTWARE


def test_open3d_missing_falls_back_to_software(monkeypatch, caplog):
    monkeypatch.setenv(RENDERER_ENV, "open3d")
    monkeypatch.setattr(backend, "_open3d_failure", None)
    monkeypatch.setattr(backend.importlib.util, "find_spec", lambda name: None)
    sphere = uv_sphere()
    with caplog.at_level(logging.WARNING, logger="animsynth.render"):
        rendered = field_picture(sphere, x_halves(sphere), FRONT)
    assert rendered.renderer == backend.SOFTWARE and "not installed" in caplog.text


def test_stuck_worker_is_stopped_and_replaced_by_software(monkeypatch, tmp_path):
    monkeypatch.setenv(RENDERER_ENV, "open3d")
    monkeypatch.setattr(backend, "_open3d_failure", None)
    monkeypatch.setattr(backend.importlib.util, "find_spec", lambda name: object())
    sleeper = tmp_path / "sleeper"
    sleeper.write_text("#!/bin/sh\nexec sleep 30\n")
    sleeper.chmod(0o755)
    monkeypatch.setattr(backend.sys, "executable", str(sleeper))
    monkeypatch.setattr(backend, "WORKER_TIMEOUT", 0.5)
    monkeypatch.setattr(backend, "WORKER_TIMEOUT_PER_PANEL", 0.0)
    sphere = uv_sphere()
    assert field_picture(sphere, x_halves(sphere), FRONT).renderer == backend.SOFTWARE
    assert "longer than" in backend._open3d_failure


def test_unknown_renderer_name_is_an_input_error(monkeypatch):
    monkeypatch.setenv(RENDERER_ENV, "povray")
    with pytest.raises(ValueError, match="povray"):
        backend.requested_renderer()


def test_png_names_its_renderer_and_is_written_atomically(tmp_path, software):
    sphere = uv_sphere()
    rendered = field_picture(sphere, x_halves(sphere), FRONT)
    path = tmp_path / "out" / "heat.png"
    write_png(path, rendered.images[0], rendered.renderer)
    with Image.open(path) as png:
        assert png.size == (160, 120)
        assert png.text["Renderer"] == backend.SOFTWARE
    assert [p.name for p in path.parent.iterdir()] == ["heat.png"]  # no temporary left


def test_partition_gives_parts_distinct_colours_and_fades_the_unselected(software):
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


def test_partition_flexible_faces_are_grey(software):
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


def test_pair_shows_both_meshes_side_by_side_at_one_scale(software):
    small, large = uv_sphere(radius=1.0), uv_sphere(radius=2.0)
    image = pair_picture(small, large, View(200, 150)).images[0]
    assert_picture(image, (150, 2 * 200 + GAP))
    left, right = foreground(image[:, :200]), foreground(image[:, 200 + GAP:])
    assert 3 < right.sum() / left.sum() < 5  # twice the radius, four times the area
    assert (image[:, 200:200 + GAP] == GAP_COLOR).all()
    each = pair_picture(small, large, View(200, 150), shared_camera=False).images[0]
    assert abs(foreground(each[:, :200]).sum() / foreground(each[:, 200 + GAP:]).sum() - 1) < 0.05


def test_filmstrip_has_n_panels_from_first_to_last_frame_with_one_camera(software):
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


def test_filmstrip_grid_leaves_the_last_cells_white(software):
    image = filmstrip_picture(rolling_ball(k=5), 5, View(60, 40), columns=3).images[0]
    assert image.shape == (2 * 40 + GAP, 3 * 60 + 2 * GAP, 3)
    assert (image[40 + GAP:, 2 * (60 + GAP):] == 255).all()


def test_gif_has_a_frame_per_animation_frame_and_loops(tmp_path, software):
    animation = rolling_ball(k=6)
    rendered = animation_pictures(animation, View(80, 60))
    write_movie(tmp_path / "ball.gif", rendered.images, animation.fps, rendered.renderer)
    with Image.open(tmp_path / "ball.gif") as gif:
        assert gif.n_frames == 6 and gif.size == (80, 60)
        assert gif.info["loop"] == 0 and abs(gif.info["duration"] - 1000 / 12) < 10
        assert b"software" in gif.info["comment"]
    every_other = animation_pictures(animation, View(80, 60), step=2)
    assert len(every_other.images) == 3


def test_movie_needs_a_known_extension(tmp_path):
    with pytest.raises(ValueError, match="use .gif or .mp4"):
        write_movie(tmp_path / "ball.avi", [np.zeros((8, 8, 3), np.uint8)], 12, "x")
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(importlib.util.find_spec("imageio_ffmpeg") is None,
                    reason="imageio-ffmpeg is not installed")
def test_mp4_is_written_when_imageio_ffmpeg_is_there(tmp_path, software):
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


def test_scaled_mesh_gives_the_same_picture(software):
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


def test_picture_nodes_run_in_a_graph_and_rerun_from_cache(tmp_path, software):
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
