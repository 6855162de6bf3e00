"""The .glb writer checked by an independent reader (pygltflib, a test-only dependency)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.formats import read_animation, write_animation
from animsynth.nodes.formats.gltf import write_glb
from animsynth.nodes.mesh import Animation, Mesh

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
    """An accessor's data through pygltflib's buffer view bookkeeping."""
    accessor = gltf.accessors[index]
    view = gltf.bufferViews[accessor.bufferView]
    dtype = {5126: "<f4", 5125: "<u4"}[accessor.componentType]
    width = {"SCALAR": 1, "VEC3": 3}[accessor.type]
    blob = gltf.binary_blob()
    start = view.byteOffset + (accessor.byteOffset or 0)
    values = np.frombuffer(blob, dtype=dtype, count=accessor.count * width, offset=start)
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
