"""The studio (issue 7): picking, brushing, colouring and scribble edits without a browser,
then, when Playwright and Debian's chromium are there, the web app in a headless browser."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from animsynth.graph import load_graph
from animsynth.nodes.formats import read_animation
from animsynth.runtime.cli import build_parser, load_plugins
from animsynth.runtime.session import Session
from animsynth.runtime.studio import (
    StudioModel,
    brush_faces,
    face_centroids,
    face_groups,
    heat_labels,
    inside_folder,
    layer_labels,
    painted,
    pick_face,
    result_ref,
    scribble_changes,
    scribble_nodes,
)

MONSTER = Path(__file__).resolve().parents[1] / "graphs" / "monster.json"
CHROMIUM = Path("/usr/bin/chromium")


def grid(n: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """An n x n grid of unit squares in the z = 0 plane, two triangles a square."""
    xs, ys = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    vertices = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    faces = []
    for i in range(n):
        for j in range(n):
            a, b = i * (n + 1) + j, (i + 1) * (n + 1) + j
            faces += [[a, b, b + 1], [a, b + 1, a + 1]]
    return vertices, np.array(faces)


# -- pure logic ---------------------------------------------------------------------------

def test_a_ray_picks_the_face_under_it_from_either_side():
    vertices, faces = grid()
    centre = face_centroids(vertices, faces)[13]
    for side in (1.0, -1.0):
        hit = pick_face(vertices, faces, centre + [0, 0, 2 * side], [0, 0, -3 * side])
        assert hit.face == 13
        np.testing.assert_allclose(hit.point, centre, atol=1e-12)
        assert hit.distance == pytest.approx(2.0)


def test_the_nearest_of_two_stacked_faces_is_picked():
    vertices, faces = grid(1)
    lifted = np.vstack([vertices, vertices + [0, 0, 1]])
    stacked = np.vstack([faces, faces + len(vertices)])
    hit = pick_face(lifted, stacked, [0.2, 0.7, 5], [0, 0, -1])
    assert hit.face == 3 and hit.point[2] == pytest.approx(1.0)


@pytest.mark.parametrize("origin, direction", [
    ([0.5, 0.5, 1], [0, 0, 1]),        # pointing away
    ([9, 9, 1], [0, 0, -1]),           # beside the mesh
    ([0.5, 0.5, 1], [0, 0, 0]),        # no direction
    ([np.nan, 0, 1], [0, 0, -1]),      # malformed
])
def test_a_ray_that_misses_picks_nothing(origin, direction):
    vertices, faces = grid()
    assert pick_face(vertices, faces, origin, direction) is None


def test_the_brush_takes_the_faces_whose_centroid_is_within_its_radius():
    vertices, faces = grid()
    centroids = face_centroids(vertices, faces)
    brushed = brush_faces(vertices, faces, [2, 2, 0], 1.0)
    expected = np.flatnonzero(np.linalg.norm(centroids - [2, 2, 0], axis=1) <= 1.0)
    np.testing.assert_array_equal(brushed, expected)
    assert len(brushed) == 8  # the two triangles of each square around the corner (2, 2)
    assert len(brush_faces(vertices, faces, [2, 2, 0], 0.1)) == 0


def test_paint_adds_erase_removes_and_the_scribble_becomes_a_face_list():
    mask = np.array([True, True, False, False, False])
    np.testing.assert_array_equal(painted(mask, np.array([2, 3]), erase=False), [1, 1, 1, 1, 0])
    np.testing.assert_array_equal(painted(mask, np.array([0, 4]), erase=True), [0, 1, 0, 0, 0])
    assert scribble_changes({"spheres": [[0, 0, 0, 1]]}, mask) == {"faces": [0, 1], "spheres": []}
    assert scribble_changes({"faces": [0, 1]}, mask) == {}


def test_layers_colour_their_faces_later_ones_on_top():
    labels = layer_labels(5, [np.array([1, 1, 0, 0, 0], bool), np.array([0, 1, 1, 0, 0], bool)])
    np.testing.assert_array_equal(labels, [0, 1, 1, -1, -1])
    groups = face_groups(labels)
    assert {k: list(v) for k, v in groups.items()} == {-1: [3, 4], 0: [0], 1: [1, 2]}
    np.testing.assert_array_equal(heat_labels(np.array([0.0, 0.5, 1.0, np.nan, 2.0]), 4),
                                  [0, 2, 3, 0, 3])


def test_files_stay_inside_the_graph_folder(tmp_path):
    assert inside_folder(tmp_path, "mine.json") == (tmp_path / "mine.json").resolve()
    for name in ("../mine.json", "/etc/mine.json", "sub/../../mine.json", "mine.txt"):
        with pytest.raises(ValueError):
            inside_folder(tmp_path, name)
    (tmp_path / "out").symlink_to("/tmp")
    with pytest.raises(ValueError):
        inside_folder(tmp_path, "out/mine.json")


def test_the_studio_command_listens_on_this_machine_by_default():
    args = build_parser().parse_args(["studio", "g.json"])
    assert (args.host, args.port) == ("127.0.0.1", 8080)


# -- on the demo graph --------------------------------------------------------------------

@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    """A studio model over a copy of monster.json, run once (about 3 s)."""
    load_plugins()
    folder = tmp_path_factory.mktemp("studio")
    shutil.copy(MONSTER, folder / "monster.json")
    model = StudioModel(Session(load_graph(folder / "monster.json"), cache_dir=False))
    model.run()
    return model


def ray_onto(model: StudioModel, face: int) -> tuple[np.ndarray, np.ndarray]:
    """A ray that arrives at a face's centroid along its normal, from just outside."""
    mesh = model.target_mesh()
    a, b, c = mesh.vertices[mesh.faces[face]]
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal)
    centre = (a + b + c) / 3
    return centre + 1e-3 * normal, -normal


def test_the_studio_finds_the_layers_the_target_and_the_result(studio):
    assert scribble_nodes(studio.graph) == ["wings_scribble", "legs_scribble", "arms_scribble"]
    assert studio.mesh_ref == "monster.mesh" and result_ref(studio.graph) == "animation.animation"
    chain = studio.chains["legs_scribble"]
    assert (chain.selection, chain.weights) == ("legs_selection.selection", "legs_weights.weights")
    assert (chain.layer_node, chain.source, chain.markers) == ("legs", "legs_source", "legs_markers")
    assert not {"save_npz", "filmstrip", "movie"} & set(studio.targets())
    labels = studio.labels("scribbles", "wings_scribble")
    assert set(np.unique(labels)) == {-1, 0, 1, 2}


def test_an_edit_changes_only_its_scribble_and_recomputes_only_downstream(studio):
    before = {node_id: spec.to_json() for node_id, spec in studio.graph.nodes.items()}
    frames_before = studio.animation().frames.copy()
    mesh = studio.target_mesh()
    wing = np.flatnonzero(studio.value("wings_scribble"))
    # The scribbled face nearest the centre of the left wing's sphere in monster.json.
    face = int(wing[np.argmin(np.linalg.norm(
        face_centroids(mesh.vertices, mesh.faces[wing]) - [-0.1, 1.55, 0.85], axis=1))])
    origin, direction = ray_onto(studio, face)
    edit = studio.paint("wings_scribble", origin, direction, radius=0.8, erase=True)

    assert face in edit.faces
    assert not studio.value("wings_scribble")[edit.faces].any()
    changed = [n for n, spec in studio.graph.nodes.items() if spec.to_json() != before[n]]
    assert changed == ["wings_scribble"]
    computed = {n for n, s in edit.result.statuses.items() if s == "computed"}
    downstream = nx.descendants(studio.graph.dag, "wings_scribble") | {"wings_scribble"}
    assert "wings_scribble" in computed and "animation" in computed
    assert computed <= downstream
    assert edit.result.statuses["legs_weights"] == "cached"
    assert not np.allclose(studio.animation().frames, frames_before)


def test_a_saved_graph_loads_with_the_edit(studio):
    path = studio.save("edited.json")
    assert path.parent == Path(studio.graph.base_dir).resolve()
    saved = json.loads(path.read_text())["nodes"]["wings_scribble"]["params"]
    assert saved == studio.graph.nodes["wings_scribble"].params  # edited or not
    assert load_graph(path) == studio.graph
    with pytest.raises(ValueError):
        studio.save("../escaped.json")


def test_a_graph_saved_from_the_studio_runs_to_the_animation_it_showed(studio, tmp_path):
    path = studio.save("shown.json")
    report = tmp_path / "report.json"
    run = subprocess.run([sys.executable, "-m", "animsynth.runtime.cli", "run", str(path),
                          "--no-cache", "-q", "--report", str(report)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    written = read_animation(Path(path).parent / "out" / "monster.npz")
    # The saved file holds float32, as every writer does.
    np.testing.assert_allclose(written.frames, studio.animation().frames, atol=1e-5)


def test_malformed_edits_are_rejected_and_leave_the_graph_alone(studio):
    before = studio.graph.to_json()
    for layer, radius in (("no_such_layer", 0.1), ("legs_scribble", -1.0),
                          ("legs_scribble", float("nan")), ("legs_scribble", "big")):
        with pytest.raises(ValueError):
            studio.paint(layer, [0, 0, 5], [0, 0, -1], radius)
    assert studio.paint("legs_scribble", [0, 50, 0], [0, 1, 0], 0.1) is None  # a miss
    assert studio.graph.to_json() == before


# -- in a real browser --------------------------------------------------------------------

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def to_pixels(camera, point: np.ndarray) -> tuple[float, float]:
    """Where a world point appears on a client's canvas, from the camera the client reported
    (viser's camera frame is OpenCV's: x right, y down, z forward; fov is vertical)."""
    from viser.transforms import SO3

    local = SO3(np.asarray(camera.wxyz)).as_matrix().T @ (point - np.asarray(camera.position))
    focal = camera.image_height / 2 / np.tan(camera.fov / 2)
    return (camera.image_width / 2 + focal * local[0] / local[2],
            camera.image_height / 2 + focal * local[1] / local[2])


def wait_for(condition, seconds: float = 20.0) -> bool:
    """Poll a condition until it holds or the time is up."""
    import time

    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    return False


@pytest.fixture
def browser_page():
    """A page of Debian's chromium driven by Playwright; skips when either is missing."""
    playwright_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed "
                                         "(pip install playwright; no browser download needed)")
    pytest.importorskip("viser", reason="viser is not installed (pip install viser)")
    if not CHROMIUM.is_file():
        pytest.skip(f"no chromium at {CHROMIUM} (apt-get install -y chromium)")
    with playwright_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield browser.new_page(viewport={"width": 1280, "height": 800})
        finally:
            browser.close()


def test_painting_in_the_browser_recomputes_downstream_and_replays(browser_page, tmp_path):
    from animsynth.runtime.studio import serve

    load_plugins()
    shutil.copy(MONSTER, tmp_path / "monster.json")
    app = serve(Session(load_graph(tmp_path / "monster.json"), cache_dir=False), port=18765)
    try:
        page = browser_page
        page.goto(f"http://127.0.0.1:{app.port}/")
        assert wait_for(lambda: any(c.camera.update_timestamp for c in app.server.get_clients()
                                    .values())), "the page never reported its camera"
        app.playing.value = False  # hold one frame so the canvas can be compared
        app.tool.value, app.radius.value = "erase", 0.8
        camera = next(iter(app.server.get_clients().values())).camera
        model = app.model
        before = model.graph.nodes["wings_scribble"].to_json()
        frames_before = model.animation().frames.copy()
        canvas = page.locator("canvas[data-engine]")
        page.wait_for_timeout(1000)  # let the meshes arrive and draw
        shot_before = canvas.screenshot(path=str(tmp_path / "before.png"))

        x, y = to_pixels(camera, np.array([-0.1, 1.55, 0.85]))  # the left wing's sphere
        page.mouse.click(x, y)
        assert wait_for(lambda: "erased" in app.status.content), "the click did not paint"
        assert model.graph.nodes["wings_scribble"].to_json() != before

        computed = {n for n, s in model.last.statuses.items() if s == "computed"}
        assert "animation" in computed
        assert computed <= nx.descendants(model.graph.dag, "wings_scribble") | {"wings_scribble"}
        assert not np.allclose(model.animation().frames, frames_before)
        np.testing.assert_allclose(app.result_handle.vertices,
                                   model.animation().frames[app.frame], atol=1e-5)

        page.wait_for_timeout(1000)
        shot_after = canvas.screenshot(path=str(tmp_path / "after.png"))
        from io import BytesIO

        from PIL import Image

        pixels = [np.asarray(Image.open(BytesIO(shot)).convert("L"), dtype=float)
                  for shot in (shot_before, shot_after)]
        assert pixels[1].std() > 5, "the canvas is blank"
        assert np.abs(pixels[1] - pixels[0]).max() > 50, "the picture did not change"
    finally:
        app.stop()
