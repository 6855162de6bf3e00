"""The studio in a real browser (issue 7): Debian's chromium driven by Playwright paints,
places markers and poses through viser's pointer events; skipped without either.

The browser is waited on for conditions (a status line, a stroke's moves arriving, a
settled picture), never for fixed times.
"""

from __future__ import annotations

import os
import time
from io import BytesIO
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from PIL import Image
from studiotools import monster_session

from animsynth.nodes.kernels.mesh import face_centroids
from animsynth.nodes.kernels.picking import brush_faces, pick_face

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
DOCS = Path(__file__).resolve().parents[1] / "docs"  # the README's studio pictures


def to_pixels(camera, point: np.ndarray) -> tuple[float, float]:
    """Where a world point appears on a client's canvas, from the camera the client reported
    (viser's camera frame is OpenCV's: x right, y down, z forward; fov is vertical)."""
    from viser.transforms import SO3

    local = SO3(np.asarray(camera.wxyz)).as_matrix().T @ (point - np.asarray(camera.position))
    focal = camera.image_height / 2 / np.tan(camera.fov / 2)
    return (camera.image_width / 2 + focal * local[0] / local[2],
            camera.image_height / 2 + focal * local[1] / local[2])


def wait_for(condition, seconds: float = 300.0) -> bool:
    """Poll a condition until it holds; ``seconds`` is a watchdog for a test that would
    otherwise hang, generous so that a busy machine only makes the test slower."""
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
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            # Playwright's 30 s default fails screenshots on a loaded machine; a watchdog
            # only, the test waits on what the page shows.
            page.set_default_timeout(300_000)
            yield page
        finally:
            browser.close()


@pytest.fixture
def served_monster(browser_page, studio_template, tmp_path):
    """The studio on a fresh copy of monster.json (its caches forked from the template run),
    open in the browser page, playback held so that pictures compare; yields (app, page,
    the camera the page reported)."""
    from animsynth.apps.studio import serve

    app = serve(monster_session(tmp_path, studio_template), port=18765)
    try:
        browser_page.goto(f"http://127.0.0.1:{app.port}/")
        # Pixels are computed from the camera the page reports: wait until it reports the
        # studio's framing, not the default it starts with.
        assert wait_for(lambda: any(np.allclose(c.camera.position, app.server.initial_camera.position,
                                                atol=1e-3) for c in app.server.get_clients().values())), \
            "the page never reported the studio's camera"
        app.playing.value = False
        yield app, browser_page, next(iter(app.server.get_clients().values())).camera
    finally:
        app.stop()


def test_painting_in_the_browser_recomputes_downstream_and_replays(served_monster, tmp_path):
    app, page, camera = served_monster
    app.tool.value, app.radius.value = "erase", 0.8
    model = app.model
    before = model.graph.nodes["wings_scribble"].to_json()
    frames_before = model.animation().frames.copy()
    canvas = page.locator("canvas[data-engine]")
    shot_before = settled_shot(canvas, tmp_path / "before.png")  # the meshes arrived and drew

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

    shot_after = settled_shot(canvas, tmp_path / "after.png", unlike=shot_before)
    pixels = [np.asarray(Image.open(BytesIO(shot)).convert("L"), dtype=float)
              for shot in (shot_before, shot_after)]
    assert pixels[1].std() > 5, "the canvas is blank"
    assert np.abs(pixels[1] - pixels[0]).max() > 50, "the picture did not change"

    # A drag along the front left leg paints the legs layer: one stroke, one run.
    app.layer.value, app.tool.value, app.radius.value = "legs_scribble", "paint", 0.12
    legs_before = model.graph.nodes["legs_scribble"].to_json()
    # Few pointer moves: a software-rendering browser takes most of a second for each.
    path = [to_pixels(camera, np.array([0.42, y, 0.32])) for y in np.linspace(0.25, 0.9, 4)]
    page.mouse.move(*path[0])
    page.mouse.down()
    for point in path[1:]:
        # viser sends drag moves at most 20 times a second, the latest when it can: each
        # move is made once the one before has reached the server.
        received = len(app.stroke)
        page.mouse.move(*point)
        assert wait_for(lambda received=received: len(app.stroke) > received), \
            "a drag move never reached the server"
    page.mouse.up()
    assert wait_for(lambda: "painted" in app.status.content), "the drag did not paint"
    assert model.graph.nodes["legs_scribble"].to_json() != legs_before
    computed = {n for n, s in model.last.statuses.items() if s == "computed"}
    assert computed <= nx.descendants(model.graph.dag, "legs_scribble") | {"legs_scribble"}

    # The README's pictures: the scribbles with the result, then the partition overlay.
    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
    # They go to docs/ when ANIMSYNTH_WRITE_DOCS=1, so that a plain test run leaves the
    # checkout as it was.
    pictures = DOCS if os.environ.get("ANIMSYNTH_WRITE_DOCS") == "1" else tmp_path
    scribbles = settled_shot(page, pictures / "studio-scribbles.png")
    app.overlay.value = "partitions"
    settled_shot(page, pictures / "studio-partitions.png", unlike=scribbles)
    for name in ("studio-scribbles.png", "studio-partitions.png"):
        grey = np.asarray(Image.open(pictures / name).convert("L"), dtype=float)
        assert grey.std() > 5, f"{name} is blank"


def settled_shot(locator, path: Path | None = None, unlike: bytes | None = None) -> bytes:
    """A screenshot once the page has drawn: not blank, the same twice running, and
    (given ``unlike``) different from an earlier one; waits as long as drawing takes."""
    def grey(shot: bytes) -> np.ndarray:
        return np.asarray(Image.open(BytesIO(shot)).convert("L"), dtype=float)

    shots = [locator.screenshot()]

    def settled() -> bool:
        shots.append(locator.screenshot())
        last, previous = grey(shots[-1]), grey(shots[-2])
        changed = unlike is None or np.abs(last - grey(unlike)).max() > 50
        return last.std() > 5 and np.array_equal(last, previous) and changed

    assert wait_for(settled), "the page never settled on a drawn picture"
    if path is not None:
        Path(path).write_bytes(shots[-1])
    return shots[-1]


def visible_point_of(mesh, faces: np.ndarray, camera) -> np.ndarray:
    """A centroid of one of ``faces`` that the camera's ray through it hits first (so a
    click there picks that face, not a neighbour in front of it), nearest first."""
    centroids = face_centroids(mesh.vertices, mesh.faces[faces])
    eye = np.asarray(camera.position)
    for index in np.argsort(np.linalg.norm(centroids - eye, axis=1)):
        hit = pick_face(mesh.vertices, mesh.faces, eye, centroids[index] - eye)
        if hit is not None and hit.face == faces[index]:
            return centroids[index]
    raise AssertionError("no face of the part is visible from the camera")


def frontmost(points: np.ndarray, camera) -> int:
    """The index of the point nearest the camera along its view axis: visible on its mesh."""
    from viser.transforms import SO3

    forward = SO3(np.asarray(camera.wxyz)).as_matrix()[:, 2]
    return int(np.argmin(points @ forward))


def test_markers_and_a_pose_edit_by_clicks_in_the_browser(served_monster):
    app, page, camera = served_monster
    model = app.model
    canvas = page.locator("canvas[data-engine]")
    settled_shot(canvas)  # the meshes arrived and drew

    # A marker pair: a vertex of the legs' source (drawn at rest in the row below), then
    # one of the target.
    app.layer.value, app.tool.value = "legs_scribble", "markers"
    settled_shot(canvas)  # the sources redrawn at rest, where markers are placed
    source = model.value(model.chain("legs_scribble", "source_mesh").source_mesh)
    on_screen = source.vertices + app.source_offsets()["legs_scribble"]
    pairs_before = len(model.markers("legs_scribble"))
    page.mouse.click(*to_pixels(camera, on_screen[frontmost(on_screen, camera)]))
    assert wait_for(lambda: "source vertex" in app.status.content), app.status.content
    target = model.target_mesh().vertices
    page.mouse.click(*to_pixels(camera, target[frontmost(target, camera)]))
    assert wait_for(lambda: "marker pair added" in app.status.content), app.status.content
    assert len(model.markers("legs_scribble")) == pairs_before + 1
    assert model.graph.nodes["legs_markers"].type == "load_markers"

    # A pose edit: click the front of the front left leg, turn it, commit it.
    app.tool.value = "pose"
    settled_shot(canvas)
    mesh = model.target_mesh()
    parts = model.value("legs_partition").parts
    leg = brush_faces(mesh.vertices, mesh.faces, [0.42, 0.4, 0.2], 0.3)
    part = np.bincount(parts[leg][parts[leg] >= 0]).argmax()
    faces = np.flatnonzero(parts == part)
    page.mouse.click(*to_pixels(camera, visible_point_of(mesh, faces, camera)))
    assert wait_for(lambda: "pose:" in app.status.content), app.status.content
    app.angle.value = 40.0
    assert wait_for(lambda: "40 degrees" in app.status.content), app.status.content
    shown = np.asarray(app.result_handle.vertices)
    assert not np.allclose(shown, model.animation().frames[app.frame], atol=1e-3)
    page.get_by_role("button", name="commit pose").click()
    assert wait_for(lambda: "pose committed" in app.status.content), app.status.content
    rotations = model.graph.nodes[model.result_node].inputs["rotations"]
    assert model.graph.nodes[rotations].type == "pose"
    # The committed result shows, on its frame, what the preview showed.
    np.testing.assert_allclose(model.animation().frames[app.frame], shown, atol=1e-4)


