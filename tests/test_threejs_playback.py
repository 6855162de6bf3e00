"""three.js plays a 2,500-frame .glb written by animsynth (issue 15), in Debian's chromium
driven by Playwright; skipped without Playwright, chromium or a local copy of three.js.

The old file, one morph target per frame in one mesh, stayed frozen in three.js past 2048
frames: WebGL 2 holds a mesh's morph targets in a texture array of at most 2048 layers
(``texSubImage3D`` out of range). The page here loads the file with three.js's GLTFLoader,
plays its clip with an AnimationMixer and checks, at frames inside the first mesh, at its
seams and past 2048:

- what three.js's morph shader computes, evaluated on the CPU from the influences the
  mixer set (positions = base + sum of influence k times target k, the visible node's
  world matrix applied), is the animation's frame;
- what the GPU drew is the picture of that frame drawn as a plain mesh, WebGL reported no
  error, and neighbouring frames give different pictures (the playback is not frozen).

three.js is not vendored: CI installs it with ``npm install --prefix .ci/node three``;
``THREE_JS_DIR`` names another copy (the folder holding ``build/three.module.js``).
"""

from __future__ import annotations

import base64
import functools
import http.server
import os
import threading
from pathlib import Path

import numpy as np
import pytest
from browsertools import CHROMIUM, CHROMIUM_ARGS
from synthetic import icosphere

from animsynth.nodes.formats import write_animation
from animsynth.nodes.formats.common import mesh_size
from animsynth.nodes.formats.gltf import MAX_TARGETS_PER_MESH
from animsynth.nodes.kernels.mesh import Animation

REPO = Path(__file__).resolve().parents[1]
N_FRAMES, FPS = 2500, 30.0
# The writer's meshes hold frames 0-511, 511-1022, 1022-1533, 1533-2044 and 2044-2499:
# frames inside the first mesh, both sides of three seams, both sides of 2048 and the end.
FRAMES = [0, 1, 255, 510, 511, 512, 1022, 2043, 2044, 2047, 2048, 2049, 2300, 2498, 2499]
# The GL driver's note that reading pixels back waits for the GPU: the test's own doing.
NOT_COMPLAINTS = ["GPU stall due to ReadPixels"]
SIDE = 160  # the canvas, in pixels: enough facets to tell neighbouring frames apart
# Pictures of one shape differ in a few edge pixels that round the other way (at most 2
# of 25,600 measured); neighbouring frames in over 140.
SAME = 0.002

PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><link rel="icon" href="data:,">
<script type="importmap">
{"imports": {"three": "/three/build/three.module.js", "three/addons/": "/three/examples/jsm/"}}
</script></head>
<body><canvas id="view" width="%(side)d" height="%(side)d"></canvas>
<script>
// A module that fails to load or throws (no WebGL) reports it, instead of leaving the test
// waiting for the watchdog; capturing also sees the script element's load errors.
window.addEventListener("error", (e) => {
  window.player = { error: e.message || `cannot load ${e.target.src || "the page's module"}` };
}, true);
</script>
<script type="module">
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

const canvas = document.getElementById("view");
// preserveDrawingBuffer: the pixels are read back after the frame was drawn.
const renderer = new THREE.WebGLRenderer({ canvas, preserveDrawingBuffer: true });
const gl = renderer.getContext();
const camera = new THREE.PerspectiveCamera(40, 1, 0.1, 100);
camera.position.set(2.5, 1.5, 5.0);
camera.lookAt(0, 0.2, 0);
// Flat shading takes its normals from the drawn positions alone, so the file's picture and
// the plain mesh's picture of the same positions are the same picture.
const material = new THREE.MeshNormalMaterial({ flatShading: true });
const expected = new THREE.Scene();
const errors = [];
let scene, mixer, action, meshes;

function show(frame, fps) {
  // reset: an action clamped at the clip's end pauses, and a paused action ignores setTime.
  action.reset();
  mixer.setTime(frame / fps);
  scene.updateMatrixWorld(true);
}

function drawn(root) {
  renderer.render(root, camera);
  const bytes = new Uint8Array(canvas.width * canvas.height * 4);
  gl.readPixels(0, 0, canvas.width, canvas.height, gl.RGBA, gl.UNSIGNED_BYTE, bytes);
  const error = gl.getError();
  if (error !== 0) errors.push(error);
  let text = "";
  for (let i = 0; i < bytes.length; i += 0x8000) {
    text += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  }
  return btoa(text);
}

// What three.js's morph shader computes, on the CPU: relative targets weighted by the
// influences the mixer set, then the node's world matrix.
function played(mesh) {
  const base = mesh.geometry.attributes.position;
  const targets = mesh.geometry.morphAttributes.position;
  const influences = mesh.morphTargetInfluences;
  const point = new THREE.Vector3();
  const out = [];
  for (let i = 0; i < base.count; i++) {
    point.fromBufferAttribute(base, i);
    for (let k = 0; k < targets.length; k++) {
      point.x += influences[k] * targets[k].getX(i);
      point.y += influences[k] * targets[k].getY(i);
      point.z += influences[k] * targets[k].getZ(i);
    }
    point.applyMatrix4(mesh.matrixWorld);
    out.push(point.x, point.y, point.z);
  }
  return out;
}

// A node scaled to zero draws nothing. Its world matrix says so: getWorldScale does not,
// three.js decomposes a singular matrix into scale 1.
function visible() {
  return meshes.filter((mesh) => mesh.matrixWorld.determinant() !== 0);
}

window.play = (frames, fps) => frames.map((frame) => {
  show(frame, fps);
  const shown = visible();
  return { visible: shown.map((m) => m.name), positions: shown.length ? played(shown[0]) : [] };
});

window.picture = (frame, fps) => { show(frame, fps); return drawn(scene); };

window.pictureOf = (positions, faces) => {
  expected.clear();
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.Float32BufferAttribute(positions, 3));
  geometry.setIndex(faces);
  expected.add(new THREE.Mesh(geometry, material));
  return drawn(expected);
};

window.glErrors = () => errors.concat([gl.getError()].filter((e) => e !== 0));

new GLTFLoader().load("creature.glb", (gltf) => {
  scene = gltf.scene;
  meshes = [];
  scene.traverse((o) => { if (o.isMesh) { o.material = material; meshes.push(o); } });
  mixer = new THREE.AnimationMixer(scene);
  // Played once and held at the end, as the writer's docstring says: looping would wrap
  // the clip's last instant, the last frame, back to frame 0.
  action = mixer.clipAction(gltf.animations[0]);
  action.setLoop(THREE.LoopOnce);
  action.clampWhenFinished = true;
  action.play();
  window.player = {
    ready: true,
    clips: gltf.animations.length,
    targets: meshes.map((m) => m.geometry.morphAttributes.position.length),
    relative: meshes.map((m) => m.geometry.morphTargetsRelative),
    layers: gl.getParameter(gl.MAX_ARRAY_TEXTURE_LAYERS),
  };
}, undefined, (error) => { window.player = { error: String(error) }; });
</script></body></html>
"""


def wavy_creature(n_frames: int) -> Animation:
    """An icosphere (162 vertices) whose equator waves round the y axis while it stretches.

    The wave turns 0.05 rad a frame, which moves vertices by over 0.01 (a third of a percent
    of the size, hundreds of times float32 rounding), and the stretch grows by 0.4 over the
    animation: no two frames are alike, not even frames i and i + 42, the wave's period.
    """
    sphere = icosphere(2)
    x, y, z = sphere.vertices.T
    phase = 0.05 * np.arange(n_frames)[:, None]
    bulge = 1 + 0.25 * np.sin(3 * np.arctan2(z, x) - phase) * (1 - y**2)
    stretch = 1 + 0.4 * np.arange(n_frames)[:, None] / (n_frames - 1)
    frames = np.stack([x * bulge, y * stretch, z * bulge], axis=-1)
    return Animation(sphere, frames, fps=FPS)


def three_js() -> Path:
    """The three.js package folder: ``THREE_JS_DIR``, else CI's npm install; skips without."""
    folder = Path(os.environ.get("THREE_JS_DIR") or REPO / ".ci" / "node" / "node_modules" / "three")
    needed = [folder / "build" / "three.module.js", folder / "examples" / "jsm" / "loaders" / "GLTFLoader.js"]
    if not all(path.is_file() for path in needed):
        pytest.skip(f"three.js not found at {folder} (npm install --prefix .ci/node three, "
                    "or set THREE_JS_DIR to a folder holding build/three.module.js)")
    return folder


class _Handler(http.server.SimpleHTTPRequestHandler):
    """The test's folder, with three.js under /three/ where the page's import map points."""

    def __init__(self, *args, three: Path, **kwargs):
        self.three = three
        super().__init__(*args, **kwargs)

    def translate_path(self, path: str) -> str:
        if path.startswith("/three/"):
            return super().translate_path(path[len("/three"):]).replace(self.directory, str(self.three), 1)
        return super().translate_path(path)

    def log_message(self, *args) -> None:  # the test's output shows failures, not requests
        pass


@pytest.fixture
def served(tmp_path):
    """A local http server over ``tmp_path`` and three.js; yields its address."""
    handler = functools.partial(_Handler, directory=str(tmp_path), three=three_js())
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join()


@pytest.fixture
def browser_page():
    """A page of Debian's chromium driven by Playwright and the console's errors and warnings;
    skips when either is missing."""
    playwright_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed "
                                         "(pip install playwright; no browser download needed)")
    if not CHROMIUM.is_file():
        pytest.skip(f"no chromium at {CHROMIUM} (apt-get install -y chromium)")
    with playwright_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page()
            # A watchdog only, for a loaded machine: the test waits on what the page reports.
            page.set_default_timeout(300_000)
            complaints = []

            def complain(message):
                # WebGL reports a call out of range (the old bug) as a console warning.
                if message.type in ("error", "warning") and not any(
                        note in message.text for note in NOT_COMPLAINTS):
                    complaints.append(message.text)

            page.on("console", complain)
            page.on("pageerror", lambda e: complaints.append(str(e)))
            yield page, complaints
        finally:
            browser.close()


def pixels(text: str) -> np.ndarray:
    """A picture the page read back: (SIDE, SIDE, 4) int array, base64 of RGBA bytes."""
    return np.frombuffer(base64.b64decode(text), dtype=np.uint8).reshape(SIDE, SIDE, 4).astype(int)


def changed(a: np.ndarray, b: np.ndarray) -> float:
    """The fraction of pixels that differ visibly between two pictures."""
    return float((np.abs(a - b).max(axis=-1) > 8).mean())


def test_threejs_plays_every_frame_of_a_2500_frame_glb(tmp_path, served, browser_page):
    page, complaints = browser_page
    animation = wavy_creature(N_FRAMES)
    write_animation(tmp_path / "creature.glb", animation)
    (tmp_path / "index.html").write_text(PAGE % {"side": SIDE})

    page.goto(f"{served}/index.html")
    page.wait_for_function("window.player !== undefined")
    player = page.evaluate("window.player")
    assert "error" not in player, f"the page failed: {player['error']} {complaints}"
    targets = player["targets"]
    # Several meshes, each within the browser's texture layers, share their seam frames.
    assert player["clips"] == 1 and len(targets) > 1 and all(player["relative"])
    assert max(targets) <= min(MAX_TARGETS_PER_MESH, player["layers"])
    assert sum(targets) - (len(targets) - 1) == N_FRAMES

    shown = page.evaluate("([frames, fps]) => window.play(frames, fps)", [FRAMES, FPS])
    tolerance = 1e-5 * mesh_size(animation.reference)  # float32 positions and key times
    for frame, state in zip(FRAMES, shown):
        assert len(state["visible"]) == 1, f"frame {frame}: meshes {state['visible']} are visible"
        positions = np.reshape(state["positions"], (-1, 3))
        error = np.abs(positions - animation.frames[frame]).max()
        assert error <= tolerance, f"frame {frame}: three.js shows positions {error:.2g} away"

    faces = animation.reference.faces.ravel().tolist()
    pictures = [(pixels(page.evaluate("([frame, fps]) => window.picture(frame, fps)", [frame, FPS])),
                 pixels(page.evaluate("([p, f]) => window.pictureOf(p, f)",
                                      [animation.frames[frame].ravel().tolist(), faces])))
                for frame in FRAMES]
    # Checked before the pictures: WebGL's own words say more than a wrong picture.
    assert complaints == [], f"the browser complained: {complaints}"
    assert page.evaluate("window.glErrors()") == [], "gl.getError() reported errors"
    for frame, (drawn, plain) in zip(FRAMES, pictures):
        # The background is opaque black; MeshNormalMaterial paints no pixel black.
        assert (drawn[..., :3].max(axis=-1) > 0).mean() > 0.1, f"frame {frame}: nothing is drawn"
        # The same positions through the morph shader and as a plain mesh.
        assert changed(drawn, plain) < SAME, f"frame {frame}: the GPU drew another shape"
    drawn = [picture for picture, _ in pictures]
    for a, b, picture_a, picture_b in zip(FRAMES, FRAMES[1:], drawn, drawn[1:]):
        assert changed(picture_a, picture_b) > SAME, f"frames {a} and {b} look the same: frozen"
