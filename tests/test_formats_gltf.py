"""The .glb writer checked by an independent reader (pygltflib, a test-only dependency) and,
when installed, the Khronos glTF validator (npm package ``gltf-validator``, run by node)."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from animsynth.nodes.formats import read_animation, write_animation
from animsynth.nodes.formats.gltf import MAX_TARGETS_PER_MESH, TARGETS_PER_MESH, write_glb
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh, vertex_normals

pygltflib = pytest.importorskip("pygltflib", reason="pygltflib reads the .glb back (pip install pygltflib)")


def bent_strip(k: int = 5) -> Animation:
    """A strip of 4 triangles whose far end lifts a little more in every frame."""
    x = np.repeat(np.arange(3.0), 2)
    vertices = np.stack([x, np.zeros(6), np.tile([0.0, 1.0], 3)], axis=1)
    faces = np.array([[0, 2, 1], [1, 2, 3], [2, 4, 3], [3, 4, 5]])
    lift = np.arange(k)[:, None] * 0.1 * x**2
    frames = vertices + np.stack([np.zeros_like(lift), lift, np.zeros_like(lift)], axis=-1)
    return Animation(Mesh(vertices, faces), frames, fps=12.0)


def accessor_values(gltf, index: int) -> np.ndarray:
    """An accessor's data through pygltflib's bookkeeping, sparse substitutions applied."""
    accessor = gltf.accessors[index]
    dtype = {5126: "<f4", 5125: "<u4"}[accessor.componentType]
    width = {"SCALAR": 1, "VEC3": 3}[accessor.type]
    blob = gltf.binary_blob()
    if accessor.bufferView is None:
        values = np.zeros(accessor.count * width, dtype=dtype)
    else:
        view = gltf.bufferViews[accessor.bufferView]
        start = view.byteOffset + (accessor.byteOffset or 0)
        values = np.frombuffer(blob, dtype=dtype, count=accessor.count * width, offset=start).copy()
    if accessor.sparse is not None:
        sparse = accessor.sparse
        index_view = gltf.bufferViews[sparse.indices.bufferView]
        value_view = gltf.bufferViews[sparse.values.bufferView]
        where = np.frombuffer(blob, dtype="<u4", count=sparse.count,
                              offset=index_view.byteOffset + (sparse.indices.byteOffset or 0))
        values.reshape(accessor.count, width)[where] = np.frombuffer(
            blob, dtype=dtype, count=sparse.count * width,
            offset=value_view.byteOffset + (sparse.values.byteOffset or 0)).reshape(-1, width)
    return values.reshape(accessor.count, width) if width > 1 else values


@pytest.fixture
def written(tmp_path):
    animation = bent_strip(48)  # an animation's usual length: 48 morph targets
    path = tmp_path / "strip.glb"
    write_animation(path, animation)
    return animation, path, pygltflib.GLTF2().load(str(path))


def test_glb_mesh_has_one_morph_target_per_frame_with_exact_min_max(written):
    animation, _, gltf = written
    primitive = gltf.meshes[0].primitives[0]
    assert primitive.mode == 4 and len(primitive.targets) == animation.n_frames
    base = gltf.accessors[primitive.attributes.POSITION]
    assert base.count == animation.reference.n_vertices
    np.testing.assert_array_equal(base.min, accessor_values(gltf, primitive.attributes.POSITION).min(0))
    faces = accessor_values(gltf, primitive.indices).reshape(-1, 3)
    np.testing.assert_array_equal(faces, animation.reference.faces)
    for i, target in enumerate(primitive.targets):
        accessor = gltf.accessors[target["POSITION"]]
        displacement = accessor_values(gltf, target["POSITION"])
        assert accessor.count == animation.reference.n_vertices
        np.testing.assert_array_equal(accessor.min, displacement.min(axis=0))
        np.testing.assert_array_equal(accessor.max, displacement.max(axis=0))
        np.testing.assert_allclose(accessor_values(gltf, primitive.attributes.POSITION) + displacement,
                                   animation.frames[i], atol=1e-6)
    assert gltf.meshes[0].weights == [1.0] + [0.0] * (animation.n_frames - 1)
    assert gltf.meshes[0].extras["targetNames"][:2] == ["frame_0000", "frame_0001"]


def test_glb_animation_shows_frame_i_alone_at_time_i_over_fps(written):
    animation, _, gltf = written
    (clip,) = gltf.animations
    (channel,) = clip.channels
    assert channel.target.node == 0 and channel.target.path == "weights"
    sampler = clip.samplers[channel.sampler]
    assert sampler.interpolation == "LINEAR"
    times = accessor_values(gltf, sampler.input)
    np.testing.assert_allclose(times, np.arange(animation.n_frames) / 12.0, rtol=1e-6)
    assert gltf.accessors[sampler.input].min == [0.0]
    assert gltf.accessors[sampler.input].max == pytest.approx([(animation.n_frames - 1) / 12.0])
    weights = accessor_values(gltf, sampler.output).reshape(len(times), -1)
    np.testing.assert_array_equal(weights, np.eye(animation.n_frames))
    assert gltf.scenes[gltf.scene].nodes == [0] and gltf.nodes[0].mesh == 0


def test_glb_container_is_aligned_and_reads_back(written):
    animation, path, _ = written
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data)
    json_length, json_type = struct.unpack_from("<II", data, 12)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    assert json_type == 0x4E4F534A and json_length % 4 == 0 and len(data) % 4 == 0
    back = read_animation(path)
    np.testing.assert_allclose(back.frames, animation.frames, atol=1e-6)
    np.testing.assert_array_equal(back.reference.faces, animation.reference.faces)
    assert back.fps == 12.0


def test_glb_step_interpolation(tmp_path):
    write_glb(tmp_path / "s.glb", bent_strip(), interpolation="STEP")
    gltf = pygltflib.GLTF2().load(str(tmp_path / "s.glb"))
    assert gltf.animations[0].samplers[0].interpolation == "STEP"
    with pytest.raises(InvalidInput, match="interpolation 'CUBIC'"):
        write_glb(tmp_path / "c.glb", bent_strip(), interpolation="CUBIC")
    assert not (tmp_path / "c.glb").exists()


def test_glb_without_morph_targets_is_rejected(tmp_path):
    gltf = pygltflib.GLTF2().load(str(_written(tmp_path)))
    gltf.meshes[0].primitives[0].targets = []
    gltf.save_binary(str(tmp_path / "plain.glb"))
    with pytest.raises(InvalidInput, match=r"plain.glb: field 'meshes\[0\].primitives\[0\].targets'"):
        read_animation(tmp_path / "plain.glb")


def _written(tmp_path):
    path = tmp_path / "w.glb"
    write_glb(path, bent_strip())
    return path


# --- normals ----------------------------------------------------------------------------------

def test_glb_base_normals_are_unit_and_targets_hold_normal_displacements(written):
    animation, _, gltf = written
    primitive = gltf.meshes[0].primitives[0]
    base = accessor_values(gltf, primitive.attributes.NORMAL)
    np.testing.assert_allclose(np.linalg.norm(base, axis=1), 1.0, atol=1e-6)
    reference = vertex_normals(animation.reference.vertices, animation.reference.faces)
    np.testing.assert_allclose(base, reference, atol=1e-6)
    for i in (0, 7, animation.n_frames - 1):
        change = accessor_values(gltf, primitive.targets[i]["NORMAL"])
        expected = vertex_normals(animation.frames[i], animation.reference.faces)
        np.testing.assert_allclose(base + change, expected, atol=1e-6)
    assert np.abs(accessor_values(gltf, primitive.targets[-1]["NORMAL"])).max() > 0.01


# --- long animations ----------------------------------------------------------------------------

def waving_strip(k: int) -> Animation:
    """The strip of :func:`bent_strip` waving up and down for ``k`` frames at 24 fps."""
    strip = bent_strip(1)
    x = strip.reference.vertices[:, 0]
    lift = np.sin(np.arange(k) / 10.0)[:, None] * 0.1 * x**2
    offsets = np.stack([np.zeros_like(lift), lift, np.zeros_like(lift)], axis=-1)
    return Animation(strip.reference, strip.reference.vertices + offsets, fps=24.0)


@pytest.fixture(scope="module")
def long_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("long")
    paths = {}
    for k in (500, 2500):
        paths[k] = folder / f"strip{k}.glb"
        write_glb(paths[k], waving_strip(k))
    paths["2048"] = folder / "strip2500-2048.glb"
    write_glb(paths["2048"], waving_strip(2500), targets_per_mesh=2048)
    return paths


def played_positions(gltf, time: float) -> np.ndarray:
    """What a player shows at ``time``: the visible node's mesh weighted by its weights channel.

    Written independently of read_glb, from pygltflib's data: STEP scales, LINEAR weights.
    """
    clip = gltf.animations[0]
    visible = []
    for channel in clip.channels:
        if channel.target.path != "scale":
            continue
        sampler = clip.samplers[channel.sampler]
        keys = accessor_values(gltf, sampler.input)
        scales = accessor_values(gltf, sampler.output)
        if scales[max(np.searchsorted(keys, time, side="right") - 1, 0)].all():
            visible.append(channel.target.node)
    assert len(visible) == 1, f"at {time} s nodes {visible} are visible"
    (node,) = visible
    (channel,) = [c for c in clip.channels if c.target.path == "weights" and c.target.node == node]
    sampler = clip.samplers[channel.sampler]
    keys = accessor_values(gltf, sampler.input)
    weights = accessor_values(gltf, sampler.output).reshape(len(keys), -1)
    row = weights[int(np.flatnonzero(np.isclose(keys, time, rtol=0, atol=1e-7))[0])]
    primitive = gltf.meshes[gltf.nodes[node].mesh].primitives[0]
    targets = np.stack([accessor_values(gltf, t["POSITION"]) for t in primitive.targets])
    return accessor_values(gltf, primitive.attributes.POSITION) + np.tensordot(row, targets, 1)


@pytest.mark.parametrize("key", [2500, "2048"])
def test_long_glb_splits_frames_over_meshes_switched_by_step_scale(long_files, key):
    gltf = pygltflib.GLTF2().load(str(long_files[key]))
    cap = 2048 if key == "2048" else TARGETS_PER_MESH
    counts = [len(m.primitives[0].targets) for m in gltf.meshes]
    assert len(counts) > 1 and max(counts) <= cap <= MAX_TARGETS_PER_MESH == 2048
    assert sum(counts) - (len(counts) - 1) == 2500  # neighbouring meshes share one frame
    scale_samplers = [gltf.animations[0].samplers[c.sampler] for c in gltf.animations[0].channels
                      if c.target.path == "scale"]
    assert len(scale_samplers) == len(counts)
    assert {s.interpolation for s in scale_samplers} == {"STEP"}
    # The weights are sparse: one stored value per key, so the weights grow linearly.
    weights = [gltf.accessors[gltf.animations[0].samplers[c.sampler].output]
               for c in gltf.animations[0].channels if c.target.path == "weights"]
    assert all(w.bufferView is None and w.sparse.count == round(w.count ** 0.5) for w in weights)
    animation = waving_strip(2500)
    for frame in (0, 1, cap - 2, cap - 1, cap, 1777, 2499):
        np.testing.assert_allclose(played_positions(gltf, frame / 24.0), animation.frames[frame],
                                   atol=1e-6)


def test_long_glb_grows_linearly_with_frames(long_files):
    small, large = long_files[500].stat().st_size, long_files[2500].stat().st_size
    assert large / small < 5.5, (small, large)
    assert long_files["2048"].stat().st_size / small < 5.5


@pytest.mark.parametrize("key", [500, 2500, "2048"])
def test_long_glb_reads_back_to_the_frames(long_files, key):
    k = 2500 if key == "2048" else key
    back = read_animation(long_files[key])
    expected = waving_strip(k)
    assert back.n_frames == k and back.fps == 24.0
    np.testing.assert_allclose(back.frames, expected.frames, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(back.reference.faces, expected.reference.faces)


def test_targets_per_mesh_is_capped_at_the_browser_limit(tmp_path):
    for bad in (1, 2049, 2.5):
        with pytest.raises(InvalidInput, match="targets_per_mesh"):
            write_glb(tmp_path / "t.glb", bent_strip(), targets_per_mesh=bad)
    assert not (tmp_path / "t.glb").exists()


def test_clip_lasts_from_frame_0_to_the_last_frame(long_files):
    """glTF has no loop flag: the clip's length is what three.js's AnimationMixer loops over."""
    gltf = pygltflib.GLTF2().load(str(long_files[2500]))
    ends = [gltf.accessors[s.input].max[0] for s in gltf.animations[0].samplers]
    starts = [gltf.accessors[s.input].min[0] for s in gltf.animations[0].samplers]
    assert min(starts) == 0.0 and max(ends) == pytest.approx(2499 / 24.0)


def _validator() -> Path | None:
    """The Khronos glTF validator from npm (``npm install gltf-validator``), if installed."""
    candidates = [os.environ.get("GLTF_VALIDATOR", "")]
    try:
        root = subprocess.run(["npm", "root", "-g"], capture_output=True, text=True, timeout=30)
        candidates.append(os.path.join(root.stdout.strip(), "gltf-validator"))
    except (OSError, subprocess.SubprocessError):
        pass
    found = [Path(c) for c in candidates if c and (Path(c) / "package.json").is_file()]
    return found[0] if found and shutil.which("node") else None


VALIDATE_JS = """
const validator = require(process.argv[1]);
const data = new Uint8Array(require("fs").readFileSync(process.argv[2]));
validator.validateBytes(data, {maxIssues: 100}).then(r => console.log(JSON.stringify(r.issues)));
"""


@pytest.mark.parametrize("key", [500, 2500, "2048"])
def test_khronos_validator_reports_no_issue(long_files, key):
    validator = _validator()
    if validator is None:
        pytest.skip("Khronos glTF validator not installed (npm install gltf-validator; "
                    "set GLTF_VALIDATOR to its folder)")
    result = subprocess.run(["node", "-e", VALIDATE_JS, str(validator), str(long_files[key])],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    issues = json.loads(result.stdout)
    assert (issues["numErrors"], issues["numWarnings"], issues["numInfos"]) == (0, 0, 0), \
        issues["messages"][:5]
