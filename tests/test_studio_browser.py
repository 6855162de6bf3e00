"""The studio in a real browser (issue 7): Debian's chromium driven by Playwright paints,
places markers and poses through viser's pointer events; skipped without either.

The browser is waited on for conditions (a status line, a stroke's moves arriving, a
settled picture), never for fixed times.
"""

from __future__ import annotations

import contextlib
import os
import re
import time
from io import BytesIO
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from browsertools import CHROMIUM, CHROMIUM_ARGS
from PIL import Image
from studiotools import FRONT_LEFT_LEG, forked_session, monster_session, part_at, plain_monster

from animsynth.apps.studio.model import mirrored_rays
from animsynth.graph import load_graph
from animsynth.nodes.kernels.mesh import face_centroids
from animsynth.nodes.kernels.picking import brush_faces, pick_face, stroke_faces

DOCS = Path(__file__).resolve().parents[1] / "docs"  # the README's studio pictures
# The leg stroke changes this many 8-pixel squares of the picture at least (it measured
# 9 and more; a mesh drawn again moves edges in 2 at most).
PAINTED_BLOCKS = 6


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


def new_page(browser):
    """A page (a tab of its own: another viser client) of the size the pictures are made at."""
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    # Playwright's 30 s default fails screenshots on a loaded machine; a watchdog only,
    # the test waits on what the page shows.
    page.set_default_timeout(300_000)
    return page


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
            yield new_page(browser)
        finally:
            browser.close()


@contextlib.contextmanager
def served(session, page, graph_name: str):
    """The studio on a session of the graph file ``graph_name``, open in the page, playback
    held so that pictures compare; yields (app, the page's tab, the camera the page
    reported)."""
    from animsynth.apps.studio import serve

    app = serve(session, port=18765, graph_name=graph_name)
    try:
        tab = open_tab(app, page)
        app.playing.value = False
        yield app, tab, tab.client.camera
    finally:
        app.stop()


def open_tab(app, page):
    """Open the studio in a page and return the page's :class:`Tab` once it reports the
    studio's camera (pixels are computed from it) and its controls are built."""
    known = set(app.tabs)
    page.goto(f"http://127.0.0.1:{app.port}/")
    # The notifications (software rendering...) would cover the scene in pictures.
    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")

    def ready():
        new = [tab for client_id, tab in list(app.tabs.items()) if client_id not in known]
        return new and np.allclose(new[0].client.camera.position,
                                   app.server.initial_camera.position, atol=1e-3) and new[0]
    assert wait_for(ready), "the page never reported the studio's camera"
    return ready()


@pytest.fixture
def served_monster(browser_page, studio_template, tmp_path):
    """The studio on a fresh copy of monster.json (its caches forked from the template run);
    yields (app, the page's tab, page, camera)."""
    with served(monster_session(tmp_path, studio_template), browser_page,
                "monster.json") as (app, tab, camera):
        yield app, tab, browser_page, camera


def drag(page, tab, path) -> None:
    """Drag along pixel positions, each move made once the one before reached the tab.

    Few moves: a software-rendering browser takes most of a second for each, and viser
    sends drag moves at most 20 times a second, the latest when it can."""
    page.mouse.move(*path[0])
    page.mouse.down()
    for point in path[1:]:
        received = len(tab.stroke)
        page.mouse.move(*point)
        assert wait_for(lambda received=received: len(tab.stroke) > received), \
            "a drag move never reached the server"


def test_painting_in_the_browser_recomputes_downstream_replays_and_undoes(served_monster, tmp_path):
    app, tab, page, camera = served_monster
    # The README's pictures go to docs/ when ANIMSYNTH_WRITE_DOCS=1, so that a plain test
    # run leaves the checkout as it was.
    pictures = DOCS if os.environ.get("ANIMSYNTH_WRITE_DOCS") == "1" else tmp_path
    tab.tool.value, tab.radius.value = "erase", 0.8
    model = app.model
    before = model.graph.nodes["wings_scribble"].to_json()
    frames_before = model.animation().frames.copy()
    canvas = page.locator("canvas[data-engine]")
    shot_before = settled_shot(canvas, tmp_path / "before.png")  # the meshes arrived and drew

    x, y = to_pixels(camera, np.array([-0.1, 1.55, 0.85]))  # the left wing's sphere
    page.mouse.click(x, y)
    assert wait_for(lambda: "erased" in tab.status.content), "the click did not paint"
    assert model.graph.nodes["wings_scribble"].to_json() != before

    computed = {n for n, s in model.last.statuses.items() if s == "computed"}
    assert "animation" in computed
    assert computed <= nx.descendants(model.graph.dag, "wings_scribble") | {"wings_scribble"}
    assert not np.allclose(model.animation().frames, frames_before)
    np.testing.assert_allclose(app.shown_result(), model.animation().frames[app.frame],
                               atol=1e-5)

    shot_erased = settled_shot(canvas, tmp_path / "after.png", unlike=shot_before)
    pixels = [grey(shot) for shot in (shot_before, shot_erased)]
    assert pixels[1].std() > 5, "the canvas is blank"
    assert np.abs(pixels[1] - pixels[0]).max() > 50, "the picture did not change"

    # A drag along the front left leg paints the legs layer: one stroke, one run.
    tab.layer.value, tab.tool.value, tab.radius.value = "legs_scribble", "paint", 0.12
    shot_unpainted = settled_shot(canvas, unlike=shot_erased)  # the legs' markers drawn
    legs_before = model.graph.nodes["legs_scribble"].to_json()
    erased_frames = model.animation().frames
    drag(page, tab, [to_pixels(camera, np.array([0.42, y, 0.32])) for y in np.linspace(0.25, 0.9, 4)])
    # Before the button is let go the stroke shows, in dabs of the layer's colour where it
    # went and the brush's ring, and nothing is applied yet.
    assert wait_for(lambda: tab.live.drawn == len(tab.stroke)), "the dabs were never drawn"
    mesh = model.target_mesh()
    np.testing.assert_array_equal(np.flatnonzero(tab.live.covered), stroke_faces(
        mesh.vertices, mesh.faces, tab.stroke, float(tab.radius.value)))
    shot_dabbed = settled_shot(page, pictures / "studio-brush.png", unlike=shot_unpainted)
    assert changed_blocks(shot_dabbed, shot_unpainted) >= PAINTED_BLOCKS, "the dabs did not show"
    assert model.graph.nodes["legs_scribble"].to_json() == legs_before
    page.mouse.up()
    assert wait_for(lambda: "painted" in tab.status.content), "the drag did not paint"
    assert model.graph.nodes["legs_scribble"].to_json() != legs_before
    computed = {n for n, s in model.last.statuses.items() if s == "computed"}
    assert computed <= nx.descendants(model.graph.dag, "legs_scribble") | {"legs_scribble"}
    painted_graph, painted_frames = model.graph.to_json(), model.animation().frames
    assert app.history.content.index("paint") < app.history.content.index("erase")

    # The README's pictures: the stroke before release (above), the scribbles with the
    # result, the partition overlay and the weights' heat map with its colour bar.
    scribbles = settled_shot(page, pictures / "studio-scribbles.png")
    tab.overlay.value = "partitions"
    partitions = settled_shot(page, pictures / "studio-partitions.png", unlike=scribbles)
    tab.overlay.value = "weights"
    settled_shot(page, pictures / "studio-weights.png", unlike=partitions)
    assert "blending weight" in tab.legend.content
    for name in ("studio-brush.png", "studio-scribbles.png", "studio-partitions.png",
                 "studio-weights.png"):
        assert grey((pictures / name).read_bytes()).std() > 5, f"{name} is blank"
    tab.overlay.value = "scribbles"
    shot_painted = settled_shot(canvas, unlike=partitions)

    # Ctrl+Z takes the stroke back: the scribble's parameters as they were, so the cache
    # answers and the result is the earlier one bit for bit; the picture is the earlier one.
    page.keyboard.press("Control+z")
    assert wait_for(lambda: "undo: paint" in tab.status.content), tab.status.content
    assert model.graph.nodes["legs_scribble"].to_json() == legs_before
    assert {n for n, s in model.last.statuses.items() if s == "computed"} == set()
    np.testing.assert_array_equal(model.animation().frames, erased_frames)
    np.testing.assert_array_equal(app.shown_result(), erased_frames[app.frame].astype(np.float32))
    shot_undone = settled_shot(canvas, unlike=shot_painted)
    assert changed_blocks(shot_painted, shot_unpainted) >= PAINTED_BLOCKS, "the stroke did not show"
    assert changed_blocks(shot_undone, shot_unpainted) <= 2, \
        "the undone picture is not the one before the stroke"
    assert "paint" in app.run_report.content and "nothing recomputed" in app.run_report.content

    # ... and the redo button brings it back.
    page.get_by_role("button", name="redo").click()
    assert wait_for(lambda: "redo: paint" in tab.status.content), tab.status.content
    assert model.graph.to_json() == painted_graph
    np.testing.assert_array_equal(model.animation().frames, painted_frames)


def grey(shot: bytes) -> np.ndarray:
    """A screenshot as grey levels."""
    return np.asarray(Image.open(BytesIO(shot)).convert("L"), dtype=float)


def changed_blocks(shot: bytes, other: bytes, size: int = 8) -> int:
    """How many ``size``-pixel squares of the scene (the control panel on its right left
    out) differ in mean colour between two pictures: a change of paint, not the pixel
    or so by which edges move when a mesh is drawn again."""
    def pooled(picture: bytes) -> np.ndarray:
        rgb = np.asarray(Image.open(BytesIO(picture)).convert("RGB"), dtype=float)
        rows, columns = rgb.shape[0] // size, int(0.7 * rgb.shape[1]) // size
        return rgb[:rows * size, :columns * size].reshape(rows, size, columns, size, 3) \
            .mean(axis=(1, 3))
    return int((np.abs(pooled(shot) - pooled(other)).max(axis=2) > 20).sum())


def settled_shot(locator, path: Path | None = None, unlike: bytes | None = None) -> bytes:
    """A screenshot once the page has drawn: not blank, the same twice running, and
    (given ``unlike``) different from an earlier one; waits as long as drawing takes."""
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


def visible_point_of(mesh, faces: np.ndarray, camera, margin: float = 0.0) -> np.ndarray:
    """A centroid of one of ``faces`` that the camera's ray through it hits first (so a
    click there picks that face, not a neighbour in front of it), nearest first; with a
    ``margin``, only of faces whose neighbours within it are all of ``faces`` (a click a
    pixel off still lands among them)."""
    centroids = face_centroids(mesh.vertices, mesh.faces[faces])
    if margin > 0:
        inside = [np.isin(brush_faces(mesh.vertices, mesh.faces, c, margin), faces).all()
                  for c in centroids]
        faces, centroids = faces[inside], centroids[inside]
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
    app, tab, page, camera = served_monster
    model = app.model
    canvas = page.locator("canvas[data-engine]")
    settled_shot(canvas)  # the meshes arrived and drew

    # A marker pair: a vertex of the legs' source (drawn at rest in the row below), then
    # one of the target.
    tab.layer.value, tab.tool.value = "legs_scribble", "markers"
    settled_shot(canvas)  # the sources redrawn at rest, where markers are placed
    source = model.value(model.chain("legs_scribble", "source_mesh").source_mesh)
    on_screen = source.vertices + app.source_offsets()["legs_scribble"]
    pairs_before = len(model.markers("legs_scribble"))
    page.mouse.click(*to_pixels(camera, on_screen[frontmost(on_screen, camera)]))
    assert wait_for(lambda: "source vertex" in tab.status.content), tab.status.content
    target = model.target_mesh().vertices
    page.mouse.click(*to_pixels(camera, target[frontmost(target, camera)]))
    assert wait_for(lambda: "marker pair added" in tab.status.content), tab.status.content
    assert len(model.markers("legs_scribble")) == pairs_before + 1
    assert model.graph.nodes["legs_markers"].type == "load_markers"

    # A pose edit: click the front of the front left leg, turn it, commit it.
    tab.tool.value = "pose"
    settled_shot(canvas)
    mesh = model.target_mesh()
    faces = part_at(model, "legs_scribble", FRONT_LEFT_LEG)
    page.mouse.click(*to_pixels(camera, visible_point_of(mesh, faces, camera, margin=0.04)))
    assert wait_for(lambda: "pose:" in tab.status.content), tab.status.content
    tab.angle.value = 40.0
    assert wait_for(lambda: "40 degrees" in tab.status.content), tab.status.content
    shown = app.shown_result()
    assert not np.allclose(shown, model.animation().frames[app.frame], atol=1e-3)
    page.get_by_role("button", name="commit pose").click()
    assert wait_for(lambda: "pose committed" in tab.status.content), tab.status.content
    rotations = model.graph.nodes[model.result_node].inputs["rotations"]
    assert model.graph.nodes[rotations].type == "pose"
    # The committed result shows, on its frame, what the preview showed.
    np.testing.assert_allclose(model.animation().frames[app.frame], shown, atol=1e-4)


def magenta(shot: bytes) -> np.ndarray:
    """(k, 2) pixel positions (x, y) of a picture's magenta pixels: the proposed markers'
    colour, which neither the meshes' overlays nor the marker dots use."""
    rgb = np.asarray(Image.open(BytesIO(shot)).convert("RGB"), dtype=int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    rows, columns = np.nonzero((r > 200) & (b > 200) & (g < 90))
    return np.column_stack([columns, rows])


def test_proposed_markers_show_on_both_meshes_and_a_click_accepts_one(served_monster, tmp_path):
    app, tab, page, camera = served_monster
    model = app.model
    pictures = DOCS if os.environ.get("ANIMSYNTH_WRITE_DOCS") == "1" else tmp_path
    canvas = page.locator("canvas[data-engine]")
    page.get_by_text("markers", exact=True).first.click()  # the folder starts closed
    tab.layer.value, tab.tool.value = "legs_scribble", "markers"
    plain = settled_shot(canvas)
    assert not len(magenta(plain))

    page.get_by_text("propose markers").click()
    assert wait_for(lambda: "proposals, most important first" in tab.proposal_list.content), \
        tab.proposal_list.content
    proposals = model.proposed_markers("legs_scribble")
    listed = [f"P{i}: {s}->{t}" for i, (s, t) in enumerate(proposals.tolist())]
    assert all(pair in tab.proposal_list.content for pair in listed)
    assert wait_for(lambda: page.get_by_text(re.compile(re.escape(listed[0]))).count() > 0)
    shot = settled_shot(canvas, unlike=plain)
    # Magenta diamonds where the proposals are, on the source (at rest in the row below)
    # and on the target, and nowhere else.
    source = model.value(model.chains["legs_scribble"].source_mesh).vertices
    points = np.concatenate([source[proposals[:, 0]] + app.source_offsets()["legs_scribble"],
                             model.target_mesh().vertices[proposals[:, 1]]])
    where = np.array([to_pixels(camera, point) for point in points])
    drawn = magenta(shot)
    assert len(drawn) > 20, "no proposal shows"
    apart = np.linalg.norm(drawn[:, None] - where[None], axis=2)
    assert apart.min(axis=1).max() < 15, "magenta away from every proposal"
    assert (apart.min(axis=0)[:len(proposals)] < 5).any() and \
        (apart.min(axis=0)[len(proposals):] < 5).any(), "no proposal shows on one of the meshes"
    # The README's picture, closer: the legs' source and the target's legs.
    low, high = points.min(axis=0), points.max(axis=0)
    middle = (low + high) / 2
    framed = settled_shot(page)
    # viser moves the point looked at with the camera: the position first, then the aim.
    camera.position = tuple(middle + np.array([0.0, 0.15, 1.0]) * 0.9 * np.linalg.norm(high - low))
    camera.look_at = tuple(middle)
    settled_shot(page, pictures / "studio-proposals.png", unlike=framed)

    # Accepting P1: typed into the page, then the button. The pair joins the markers as
    # one edit, and the proposals are made again around it.
    pairs = model.markers("legs_scribble")
    field = page.get_by_label("proposal to accept")
    field.fill("1")
    field.press("Tab")
    assert wait_for(lambda: tab.proposal_index.value == 1)
    page.get_by_role("button", name="accept proposal").click()
    assert wait_for(lambda: "proposal P1 accepted" in tab.status.content), tab.status.content
    np.testing.assert_array_equal(model.markers("legs_scribble"),
                                  [*pairs.tolist(), proposals[1].tolist()])
    assert model.history.names(1)[0] == [
        f"add marker pair {proposals[1, 0]}->{proposals[1, 1]} to legs_markers"]
    assert f"{proposals[1, 0]}->" not in tab.proposal_list.content.split("):")[1]
    assert wait_for(lambda: page.get_by_text(f"{len(pairs) + 1} pairs").count() > 0)

    page.get_by_role("button", name="undo").click()
    assert wait_for(lambda: "undo: add marker pair" in tab.status.content), tab.status.content
    np.testing.assert_array_equal(model.markers("legs_scribble"), pairs)
    assert all(pair in tab.proposal_list.content for pair in listed)


def test_page_keys_size_the_brush_and_mirror_paints_across_the_symmetry_plane(served_monster,
                                                                              monkeypatch):
    app, tab, page, camera = served_monster
    model = app.model
    mesh = model.target_mesh()
    step, largest = tab.radius.step, tab.radius.max
    assert largest <= 0.3 * np.linalg.norm(np.ptp(mesh.vertices, axis=0)) < largest + step

    def press(key: str) -> float:
        before = tab.radius.value
        page.keyboard.press(key)
        assert wait_for(lambda: tab.radius.value != before), f"{key} did not reach the server"
        return tab.radius.value

    # Page Up and Page Down are viser command hotkeys: pressed on the page, they size this
    # tab's brush by 1.25 and 0.8, in whole steps of its slider, up to the largest.
    sizes = [tab.radius.value]
    while sizes[-1] < largest:
        sizes.append(press("PageUp"))
    steps = np.array(sizes) / step
    np.testing.assert_allclose(steps[1:], np.round(steps[1:]), atol=1e-9)
    # Each press 1.25 times the last, to the nearest step; the last one stops at the largest.
    assert (np.abs(steps[1:-1] - 1.25 * np.round(steps[:-2])) <= 0.5 + 1e-9).all(), steps
    assert sizes[-1] == pytest.approx(largest) and steps[-1] < 1.25 * steps[-2] + 0.5
    # At the largest, Page Up keeps it: the presses are handled in order, so the Page Down
    # after it starts from the largest.
    page.keyboard.press("PageUp")
    page.keyboard.press("PageDown")
    expected = round(round(largest / step) * 0.8) * step
    assert wait_for(lambda: abs(tab.radius.value - expected) < 1e-9), tab.radius.value
    # Down to one step, never below: a brush of a few steps still shrinks by one.
    while tab.radius.value > step * 1.5:
        press("PageDown")
    page.keyboard.press("PageDown")
    page.keyboard.press("PageUp")
    assert wait_for(lambda: abs(tab.radius.value - 2 * step) < 1e-9), tab.radius.value

    # The mirror checkbox: a stroke up the front left leg (z > 0, facing the camera)
    # paints that leg alone, and ticked on the page, the same stroke its mirror image too.
    strokes = []
    paint_stroke = model.paint_stroke

    def recorded(layer, rays, radius, erase=False, mirror=False):
        strokes.append((list(rays), radius, mirror))
        return paint_stroke(layer, rays, radius, erase=erase, mirror=mirror)

    monkeypatch.setattr(model, "paint_stroke", recorded)
    model.paint_faces("legs_scribble", np.flatnonzero(model.value("legs_scribble")), erase=True)
    tab.layer.value, tab.radius.value = "legs_scribble", 0.08
    settled_shot(page.locator("canvas[data-engine]"))
    path = [to_pixels(camera, np.array([0.42, y, 0.32])) for y in np.linspace(0.3, 0.8, 3)]
    centroids = face_centroids(mesh.vertices, mesh.faces)
    plane = model.mirror_plane()
    assert plane[0] == 2 and abs(plane[1]) < 1e-3  # z = 0: the monster's left and right

    def stroke(mirror: bool) -> np.ndarray:
        edits = len(model.history.done)
        drag(page, tab, path)
        assert wait_for(lambda: tab.live.drawn == len(tab.stroke)), "the dabs were never drawn"
        live = np.flatnonzero(tab.live.covered)
        page.mouse.up()
        assert wait_for(lambda: len(model.history.done) == edits + 1 and not app.running), \
            tab.status.content
        rays, radius, mirrored = strokes[-1]
        assert mirrored is mirror and radius == pytest.approx(0.08)
        painted_faces = np.flatnonzero(model.value("legs_scribble"))
        one_side = stroke_faces(mesh.vertices, mesh.faces, rays, radius)
        expected = np.union1d(one_side, stroke_faces(mesh.vertices, mesh.faces,
                                                     mirrored_rays(rays, plane), radius)) \
            if mirror else one_side
        np.testing.assert_array_equal(painted_faces, expected)
        # The dabs showed what was applied, the mirror image too, before the release.
        assert np.isin(live, painted_faces).all()
        assert (centroids[live, 2] < 0).any() == mirror
        assert (centroids[one_side, 2] > 0).all()
        return painted_faces

    plain = stroke(mirror=False)
    assert (centroids[plain, 2] > 0).all()
    model.undo()
    page.get_by_text("mirror", exact=True).click()
    assert wait_for(lambda: tab.mirror.value), "the checkbox did not reach the server"
    both = stroke(mirror=True)
    assert (centroids[both, 2] < 0).sum() >= 0.5 * len(plain)


def test_two_tabs_paint_at_once_each_its_own_stroke_and_a_tab_closed_mid_drag_paints_nothing(
        served_monster):
    app, tab_a, page_a, camera = served_monster
    page_b = new_page(page_a.context.browser)
    tab_b = open_tab(app, page_b)
    model = app.model
    mesh = model.target_mesh()
    # One layer, a brush each: the tabs' tools, layers and radii are their own.
    tab_a.layer.value = tab_b.layer.value = "arms_scribble"
    tab_a.radius.value, tab_b.radius.value = 0.05, 0.1
    assert tab_a.tool.value == tab_b.tool.value == "paint"
    before = np.asarray(model.value("arms_scribble")).copy()

    # Along the horse body's flank, which faces the camera: A the back, B the front. Both
    # buttons are held at once and the moves alternate, so each stroke is under way while
    # the other one grows.
    paths = {tab: [to_pixels(camera, np.array([x, 1.05, 0.29])) for x in np.linspace(*xs, 3)]
             for tab, xs in ((tab_a, (-0.4, -0.2)), (tab_b, (0.0, 0.2)))}
    pages = {tab_a: page_a, tab_b: page_b}
    for tab, page in pages.items():
        page.mouse.move(*paths[tab][0])
        page.mouse.down()
    for step in (1, 2):
        for tab, page in pages.items():
            received = len(tab.stroke)
            page.mouse.move(*paths[tab][step])
            assert wait_for(lambda tab=tab, received=received: len(tab.stroke) > received), \
                "a drag move never reached the server"
    strokes = {tab: list(tab.stroke) for tab in pages}
    for page in pages.values():
        page.mouse.up()
    assert wait_for(lambda: all("painted" in tab.status.content for tab in pages)
                    and not app.running), [tab.status.content for tab in pages]

    faces = {tab: stroke_faces(mesh.vertices, mesh.faces, rays, float(tab.radius.value))
             for tab, rays in strokes.items()}
    assert len(np.setdiff1d(faces[tab_a], faces[tab_b])) and len(np.setdiff1d(faces[tab_b],
                                                                              faces[tab_a]))
    expected = before.copy()
    for stroke in faces.values():
        expected[stroke] = True
    np.testing.assert_array_equal(model.value("arms_scribble"), expected)
    assert [name.split()[0] for name in model.history.names(2)[0]] == ["paint", "paint"]
    # The other tab sees the edits too: the history lists both strokes on each page.
    for page in pages.values():
        assert wait_for(lambda page=page: page.locator("li", has_text=re.compile(
            r"paint \d+ faces of arms_scribble")).count() == 2)

    # B presses, drags over faces not painted yet, and is closed before it lets go: its
    # stroke is never applied.
    graph, edits = model.graph.to_json(), len(model.history.done)
    drag(page_b, tab_b, [to_pixels(camera, np.array([x, 1.2, 0.29])) for x in (0.0, 0.2)])
    unfinished = stroke_faces(mesh.vertices, mesh.faces, tab_b.stroke, float(tab_b.radius.value))
    assert not np.asarray(model.value("arms_scribble"))[unfinished].all()
    page_b.close()
    assert wait_for(lambda: tab_b.client_id not in app.tabs and not app.running)
    assert model.graph.to_json() == graph and len(model.history.done) == edits


def test_a_graph_without_layers_gets_one_layer_per_double_click_warns_and_saves_as_asked(
        browser_page, studio_template, tmp_path, monkeypatch):
    from animsynth.apps.studio import app as studio_app
    from animsynth.apps.studio.app import NO_LAYER

    path = plain_monster(tmp_path)
    opened = path.read_bytes()
    page = browser_page
    with served(forked_session(path, studio_template), page, path.name) as (app, tab, camera):
        model = app.model
        assert model.layers == [] and tab.layer.value == NO_LAYER
        assert "no layer yet" in tab.status.content

        # A double click on "add layer" adds one layer. While the first click's edit
        # runs (held here: the test has the model), the second is refused, the buttons
        # are disabled, and the page says so.
        clicks = []

        async def counted(event) -> None:  # after the studio's own callback, in order
            clicks.append(event.client_id)

        app.add_layer.on_click(counted)
        assert app.new_source.value == "legs_source"  # the source it transfers, offered
        app.new_mode.value = "compound"
        add_layer = page.get_by_role("button", name="add layer")
        with model.lock:
            add_layer.dblclick()
            assert wait_for(lambda: len(clicks) == 2), "the clicks never reached the server"
            assert "busy with add layer" in tab.status.content, tab.status.content
            assert wait_for(lambda: add_layer.is_disabled() and page.get_by_text(
                re.compile("working: add layer")).count() > 0), "the page shows no busy state"
        assert wait_for(lambda: "added layer" in tab.status.content and not app.running), \
            tab.status.content
        assert model.layers == ["layer_scribble"] and tab.layer.value == "layer_scribble"
        # A quick edit is over before the second click arrives: that is one click too.
        # The window is widened here: on a loaded machine the browser can deliver the
        # second click later than a double click's time after the first edit ended.
        assert wait_for(lambda: add_layer.is_enabled())
        with monkeypatch.context() as patched:
            patched.setattr(studio_app, "DOUBLE_CLICK_SECONDS", 1e9)
            app.clicked.clear()  # the first layer's click is long over
            add_layer.dblclick()
            assert wait_for(lambda: len(clicks) == 4 and not app.running
                            and "added layer `layer2`" in tab.status.content), tab.status.content
        assert model.layers == ["layer_scribble", "layer2_scribble"]
        assert [name.split()[0] for name in model.history.names(5)[0]] == ["add", "add"]
        layer = tab.layer.value

        # A dab far smaller than the body's stiff part selects nothing: the engine says why.
        tab.radius.value = 0.02
        page.mouse.click(*to_pixels(camera, np.array([-0.2, 1.05, 0.29])))
        assert wait_for(lambda: "painted" in tab.status.content), tab.status.content
        assert "selects none" in tab.status.content
        assert wait_for(lambda: page.get_by_text(re.compile("selects none")).count() > 0)

        # A dab over the front left leg selects it, and the compounded gallop moves it more.
        frames = model.animation().frames
        leg = part_at(model, layer, FRONT_LEFT_LEG)
        tab.radius.value = 0.35
        page.mouse.click(*to_pixels(camera, visible_point_of(model.target_mesh(), leg, camera)))
        assert wait_for(lambda: len(model.history.done) == 4 and not app.running)
        assert "painted" in tab.status.content and "warning" not in tab.status.content
        assert np.asarray(model.value(model.chains[layer].selection))[leg].all()
        assert not np.allclose(model.animation().frames, frames)

        # Save as: the name offered is new; saving again, or onto the opened graph, keeps
        # the file until "confirm overwrite" is ticked, for one save. Each save is a click
        # of its own however soon it follows the last (a person types a name between
        # them; this test can click again within a double click's time of the last end).
        monkeypatch.setattr(studio_app, "DOUBLE_CLICK_SECONDS", 0.0)
        save = page.get_by_role("button", name="save graph")
        save.click()
        assert wait_for(lambda: "saved plain-edited.json" in tab.status.content), tab.status.content
        edited = (tmp_path / "plain-edited.json").read_bytes()
        app.save_name.value = "plain.json"
        save.click()
        assert wait_for(lambda: "rejected: plain.json already exists" in tab.status.content), \
            tab.status.content
        assert path.read_bytes() == opened
        page.get_by_text("confirm overwrite").click()
        assert wait_for(lambda: app.overwrite.value)
        save.click()
        assert wait_for(lambda: "saved plain.json" in tab.status.content), tab.status.content
        assert load_graph(path) == model.saved_graph() and not app.overwrite.value
        assert (tmp_path / "plain-edited.json").read_bytes() == edited


class Traffic:
    """The bytes the server's websockets send, counted as viser hands each message over."""

    def __init__(self, monkeypatch) -> None:
        from websockets.asyncio.server import ServerConnection

        self.bytes = 0
        send = ServerConnection.send

        async def counted(connection, message, *args, **kwargs):
            self.bytes += len(message)
            return await send(connection, message, *args, **kwargs)

        monkeypatch.setattr(ServerConnection, "send", counted)


def test_playback_sends_each_frame_once_and_a_second_loop_only_shows_them(served_monster,
                                                                           monkeypatch):
    app, tab, page, camera = served_monster
    model = app.model
    # A new animation (the page played the first one while it opened): the wings'
    # scribble erased, as a stroke leaves it.
    held = app.result
    model.paint_faces("wings_scribble", np.flatnonzero(model.value("wings_scribble")),
                      erase=True)
    app.refresh()
    assert app.result is not held
    frames = model.animation().frames
    traffic = Traffic(monkeypatch)
    # Each loop ends with a line on the page: once the page shows it, it has received
    # everything the server sent before it (one connection, in order).
    mark = app.server.gui.add_markdown("")

    def loop(number: int) -> int:
        start = traffic.bytes
        for frame in range(len(frames)):
            app.frame_slider.value = frame  # what the player does at each tick
            np.testing.assert_array_equal(app.shown_result(), frames[frame].astype(np.float32))
        mark.content = f"loop {number} sent"
        assert wait_for(lambda: page.get_by_text(f"loop {number} sent").count() > 0)
        return traffic.bytes - start

    first, second = loop(1), loop(2)
    print(f"playback traffic, {len(frames)} frames of {len(frames[0])} vertices: first loop "
          f"{first} bytes, second loop {second} bytes")
    # The first loop sent the frames (the result's vertices and faces, and the sources');
    # the second showed them, a few messages a frame.
    assert first > (len(frames) - 1) * frames[0].astype(np.float32).nbytes
    assert second < 0.1 * first
    # What the browser shows is the frame held for it: two frames look different.
    shot = settled_shot(page.locator("canvas[data-engine]"))
    app.frame_slider.value = len(frames) // 2
    settled_shot(page.locator("canvas[data-engine]"), unlike=shot)
