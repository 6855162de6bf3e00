"""USD (.usd/.usda/.usdc) written by animsynth, checked with Pixar's own pxr modules.

Needs ``usd-core`` (``pip install usd-core``); skipped without it. The compliance
check uses ``UsdUtils.ComplianceChecker`` where pxr still has it (usd-core up to
25.11) and its successor, the ``UsdValidation`` framework that ``usdchecker``
runs, in later releases.
"""

from __future__ import annotations

import builtins
import sys

import numpy as np
import pytest

from animsynth.nodes.formats import read_animation, read_mesh, write_animation, write_mesh
from animsynth.nodes.formats.usd import read_usd, write_usd_animation
from animsynth.nodes.kernels import creatures
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh, vertex_normals

pxr = pytest.importorskip("pxr", reason="USD needs Pixar's usd-core (pip install usd-core)")
from pxr import Usd, UsdGeom  # noqa: E402


def monster(frames: int = 12, fps: float = 30.0) -> Animation:
    """The procedural monster stomping, at the smallest triangle count the creature node takes."""
    skeleton = creatures.creature_skeleton("monster")
    mesh = creatures.creature_mesh(skeleton, 2000)
    landmarks = creatures.creature_landmarks("monster", skeleton, mesh)
    positions = creatures.creature_frames("monster", "stomp", skeleton, mesh, landmarks, frames)
    return Animation(mesh, positions, fps)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    folder = tmp_path_factory.mktemp("usd")
    animation = monster()
    write_animation(folder / "monster.npz", animation)
    write_animation(folder / "monster.usdc", animation)
    return animation, folder


def compliance_errors(path) -> list[str]:
    """Errors that Pixar's compliance checks report for a file (empty: compliant)."""
    from pxr import UsdUtils

    if hasattr(UsdUtils, "ComplianceChecker"):
        checker = UsdUtils.ComplianceChecker()
        checker.CheckCompliance(str(path))
        return [*checker.GetErrors(), *checker.GetFailedChecks()]
    from pxr import UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    context = UsdValidation.ValidationContext(validators)
    found = context.Validate(Usd.Stage.Open(str(path)))
    return [e.GetMessage() for e in found if e.GetType() != UsdValidation.ValidationErrorType.Info]


def test_usdc_points_equal_the_npz_at_every_time_code(written):
    animation, folder = written
    with np.load(folder / "monster.npz") as npz:
        frames, faces = npz["frames"], npz["faces"]
    stage = Usd.Stage.Open(str(folder / "monster.usdc"))
    (prim,) = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    mesh = UsdGeom.Mesh(prim)
    points = mesh.GetPointsAttr()
    assert list(points.GetTimeSamples()) == list(range(animation.n_frames))
    assert stage.GetTimeCodesPerSecond() == 30.0 and stage.GetFramesPerSecond() == 30.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, animation.n_frames - 1)
    for i in range(animation.n_frames):
        at = np.array(points.Get(Usd.TimeCode(i)), dtype=np.float64)
        np.testing.assert_allclose(at, frames[i], rtol=0, atol=1e-6)
        extent = np.array(mesh.GetExtentAttr().Get(Usd.TimeCode(i)))
        np.testing.assert_allclose(extent, [frames[i].min(0), frames[i].max(0)], atol=1e-6)
        normals = np.array(mesh.GetNormalsAttr().Get(Usd.TimeCode(i)), dtype=np.float64)
        np.testing.assert_allclose(normals, vertex_normals(animation.frames[i], faces), atol=1e-5)
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    np.testing.assert_array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get()), faces.ravel())
    assert set(np.array(mesh.GetFaceVertexCountsAttr().Get())) == {3}
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetDefaultPrim().GetPath() == prim.GetParent().GetPath()


def test_usdc_passes_pixars_compliance_checks(written, tmp_path):
    _, folder = written
    assert compliance_errors(folder / "monster.usdc") == []
    # The check is not blind: a stage without the metadata it requires is reported.
    stage = Usd.Stage.CreateNew(str(tmp_path / "bare.usda"))
    UsdGeom.Mesh.Define(stage, "/bare")
    stage.GetRootLayer().Save()
    assert compliance_errors(tmp_path / "bare.usda")


@pytest.mark.parametrize("suffix", [".usd", ".usda", ".usdc"])
def test_usd_reads_back_frames_faces_and_rate(tmp_path, suffix):
    animation = monster(frames=5, fps=24.0)
    write_animation(tmp_path / f"m{suffix}", animation)
    back = read_animation(tmp_path / f"m{suffix}")
    assert back.n_frames == 5 and back.fps == 24.0
    np.testing.assert_allclose(back.frames, animation.frames, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(back.reference.faces, animation.reference.faces)
    text = (tmp_path / f"m{suffix}").read_bytes()[:8]
    assert text.startswith(b"#usda") == (suffix == ".usda")


def test_usd_reader_fan_triangulates_polygons_and_keeps_vertex_order(tmp_path):
    path = tmp_path / "quad.usda"
    path.write_text("""#usda 1.0
(
    timeCodesPerSecond = 12
)
def Mesh "quad"
{
    int[] faceVertexCounts = [4, 3]
    int[] faceVertexIndices = [0, 1, 2, 3, 1, 4, 2]
    point3f[] points = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0)]
    point3f[] points.timeSamples = {
        10: [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0)],
        11: [(0, 0, 1), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0)],
        12: [(0, 0, 2), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0)],
    }
}
""")
    back = read_animation(path)
    np.testing.assert_array_equal(back.reference.faces, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])
    np.testing.assert_array_equal(back.frames[:, 0, 2], [0, 1, 2])
    assert back.fps == 12.0 and back.reference.n_vertices == 5
    np.testing.assert_array_equal(read_mesh(path).vertices, back.reference.vertices)


def test_usd_far_from_origin_keeps_float64_through_a_translate(tmp_path):
    animation = monster(frames=3)
    far = Animation(Mesh(animation.reference.vertices + 1e6, animation.reference.faces),
                    animation.frames + 1e6, animation.fps)
    write_usd_animation(tmp_path / "far.usda", far)
    assert "xformOp:translate" in (tmp_path / "far.usda").read_text()[:2000]
    back = read_usd(tmp_path / "far.usda")
    np.testing.assert_allclose(back.frames, far.frames, rtol=0, atol=1e-6 * 2.5)


def test_save_mesh_as_usd_reads_back(tmp_path):
    mesh = monster(frames=1).reference
    write_mesh(tmp_path / "rest.usdc", mesh)
    back = read_mesh(tmp_path / "rest.usdc")
    np.testing.assert_allclose(back.vertices, mesh.vertices, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    assert compliance_errors(tmp_path / "rest.usdc") == []


def test_usd_errors_name_the_file(tmp_path):
    (tmp_path / "junk.usda").write_text("this is not usd\n")
    with pytest.raises(InvalidInput, match=r"junk.usda: not a readable USD file"):
        read_animation(tmp_path / "junk.usda")
    with pytest.raises(InvalidInput, match=r"missing.usdc: no such file"):
        read_animation(tmp_path / "missing.usdc")
    (tmp_path / "empty.usda").write_text("#usda 1.0\ndef Xform \"nothing\" {}\n")
    with pytest.raises(InvalidInput, match=r"empty.usda: no Mesh prim"):
        read_animation(tmp_path / "empty.usda")


def test_missing_usd_core_says_how_to_install_it(tmp_path, monkeypatch):
    real_import = builtins.__import__

    def no_pxr(name, *args, **kwargs):
        if name == "pxr" or name.startswith("pxr."):
            raise ImportError("No module named 'pxr'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pxr)
    monkeypatch.delitem(sys.modules, "pxr", raising=False)
    with pytest.raises(InvalidInput, match=r"a.usdc: .*pip install usd-core"):
        write_animation(tmp_path / "a.usdc", monster(frames=2))
    assert not list(tmp_path.iterdir())
