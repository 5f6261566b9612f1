"""The label backends of `redsdf generate`: igl (exact, default) and mesh-to-sdf (optional extra)."""

import sys
import types

import numpy as np
import pytest

from redsdf import RedsdfError
from redsdf.cli import main
from redsdf.data.dataset import read_dataset
from redsdf.data.generate import generate_mesh_dataset
from redsdf.data.label_backends import LABEL_BACKENDS, label_points, mesh_to_sdf_signed_distance
from redsdf.data.labels import exact_signed_distance
from redsdf.data.sampling import SURFACE, SamplingConfig
from tests.conftest import box_sdf

SMALL = SamplingConfig(surface=200, near=600, mid=300, far=200, seed=4)


def box_gradient(points: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central differences (N, 3) of the box fixture's exact SDF; unit length away from its ridges."""
    return np.stack([(box_sdf(points + eps * e) - box_sdf(points - eps * e)) / (2 * eps) for e in np.eye(3)], axis=1)


@pytest.fixture
def analytic_mesh_to_sdf(monkeypatch):
    """A stand-in ``mesh_to_sdf`` module whose ``mesh_to_sdf`` is the box fixture's exact SDF, so the
    backend's own work (centring, the seven-point stencil, normalising) is checked without the package.
    It answers in the shifted frame the backend hands it: box centre (0.1, -0.2, 0.3) minus the
    bounding-sphere centre, which for a box is the box centre, i.e. the origin."""
    calls = []

    def fake(mesh, query_points, **options):
        calls.append((len(query_points), options))
        np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-12)
        return box_sdf(query_points, center=(0.0, 0.0, 0.0)).astype(np.float32)

    monkeypatch.setitem(sys.modules, "mesh_to_sdf", types.SimpleNamespace(mesh_to_sdf=fake))
    monkeypatch.setenv("PYOPENGL_PLATFORM", "egl")
    return calls


def test_the_igl_backend_is_the_exact_labels(box_mesh):
    points = np.random.default_rng(0).uniform(-1, 1, (3000, 3))
    distance, normal = label_points(box_mesh, points, "igl")
    exact_distance, exact_normal = exact_signed_distance(box_mesh, points)
    np.testing.assert_array_equal(distance, exact_distance)
    np.testing.assert_array_equal(normal, exact_normal)
    assert LABEL_BACKENDS[0] == "igl"


def test_an_unknown_backend_or_option_fails_with_one_line(box_mesh):
    with pytest.raises(RedsdfError, match="unknown label backend 'voxels': choose from igl, mesh-to-sdf"):
        label_points(box_mesh, np.zeros((1, 3)), "voxels")
    with pytest.raises(RedsdfError, match="unknown label backend"):
        generate_mesh_dataset(box_mesh, SMALL, source="box", progress=False, labels="voxels")
    with pytest.raises(RedsdfError, match="unknown mesh-to-sdf option"):
        mesh_to_sdf_signed_distance(box_mesh, np.zeros((1, 3)), {"resolution": 64})
    with pytest.raises(RedsdfError, match="use surface_point_method 'scan'"):
        mesh_to_sdf_signed_distance(box_mesh, np.zeros((1, 3)), {"surface_point_method": "sample",
                                                                  "sign_method": "depth"})


def test_a_missing_mesh_to_sdf_names_the_extra(box_mesh, monkeypatch):
    monkeypatch.setitem(sys.modules, "mesh_to_sdf", None)  # makes `import mesh_to_sdf` fail
    monkeypatch.setenv("PYOPENGL_PLATFORM", "egl")
    with pytest.raises(RedsdfError, match=r"needs the mesh-to-sdf package: pip install 'redsdf\[mesh-to-sdf\]'"):
        label_points(box_mesh, np.zeros((4, 3)), "mesh-to-sdf")


def test_a_missing_opengl_library_fails_with_one_line(box_mesh, monkeypatch, tmp_path):
    (tmp_path / "mesh_to_sdf.py").write_text("raise ImportError('Unable to load OpenGL library', 'EGL')\n")
    monkeypatch.delitem(sys.modules, "mesh_to_sdf", raising=False)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYOPENGL_PLATFORM", "egl")
    with pytest.raises(RedsdfError, match="could not load OpenGL .* install libegl1") as err:
        label_points(box_mesh, np.zeros((4, 3)), "mesh-to-sdf")
    assert "\n" not in str(err.value)


def test_mesh_to_sdf_normals_are_central_differences_of_its_distance(box_mesh, analytic_mesh_to_sdf):
    points = np.random.default_rng(1).uniform(-1, 1, (2000, 3)) + (0.1, -0.2, 0.3)
    distance, normal = mesh_to_sdf_signed_distance(box_mesh, points, {"scan_count": 10})
    assert analytic_mesh_to_sdf == [(7 * len(points), {"scan_count": 10})]  # one call: one surface cloud
    exact = box_sdf(points)
    np.testing.assert_allclose(distance, exact, atol=1e-6)  # float32 round-off at 1 m
    gradient = box_gradient(points)
    # outside, the SDF is smooth: 5 cm off the box the stencil's (1 mm)^2 / (5 cm)^2 error stays below
    # 1e-3; inside, it is linear wherever all six stencil points (1 mm away) see the same face
    inside_one_face = exact < 0
    for offset in np.concatenate([1e-3 * np.eye(3), -1e-3 * np.eye(3)]):
        inside_one_face &= np.abs(box_gradient(points + offset) - gradient).max(axis=1) < 1e-6
    away = (exact > 0.05) | inside_one_face
    assert away.mean() > 0.8
    np.testing.assert_allclose(normal[away], gradient[away], atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-12)


def test_cli_labels_flag_is_recorded_in_the_dataset(box_mesh_file, tmp_path, analytic_mesh_to_sdf, capsys):
    counts = ["--surface", "100", "--near", "300", "--mid", "150", "--far", "100", "--quiet"]
    for backend in LABEL_BACKENDS:
        out = tmp_path / f"{backend}.h5"
        assert main(["generate", box_mesh_file, "-o", str(out), "--labels", backend, *counts]) == 0
        data = read_dataset(out)
        assert data.attrs["generator"]["labels"] == backend
        off = data.region != SURFACE
        np.testing.assert_allclose(data.distance[off], box_sdf(data.points[off]), atol=1e-6)
    assert len(analytic_mesh_to_sdf) == 1
    assert main(["generate", box_mesh_file, "-o", str(tmp_path / "default.h5"), *counts]) == 0
    assert read_dataset(tmp_path / "default.h5").attrs["generator"]["labels"] == "igl"
    capsys.readouterr()
    assert main(["generate", "--robot", "panda", "--labels", "mesh-to-sdf", "-o", str(tmp_path / "r.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "robots are labelled exactly (--labels igl)" in err


def test_mesh_to_sdf_sampled_cloud_bounds_the_exact_box_distance(box_mesh):
    """The real package on its OpenGL-free path: every cloud point lies on the box, so |d| never
    undershoots the exact distance, and overshoots by at most the widest gap in the cloud. 200k
    points on the box's 0.52 m^2 leave no empty disc wider than ~3.2 mm (sqrt(A ln n / (pi n)),
    measured largest overshoot 1.0-2.0 mm); 5 mm fails with odds ~1e-8 per run. 5 cm off the
    faces, that gap turns the normal by at most atan(5 / 50) = 5.7 degrees (measured <= 3.4)."""
    pytest.importorskip("mesh_to_sdf")
    points = np.random.default_rng(0).uniform(-1, 1, (5000, 3)) + (0.1, -0.2, 0.3)
    distance, normal = mesh_to_sdf_signed_distance(box_mesh, points, {"surface_point_method": "sample",
                                                                      "sample_point_count": 200_000})
    exact = box_sdf(points)
    overshoot = np.abs(distance) - np.abs(exact)
    assert overshoot.min() > -1e-6 and overshoot.max() < 5e-3
    clear = np.abs(exact) > 0.01
    np.testing.assert_array_equal(np.sign(distance[clear]), np.sign(exact[clear]))
    gradient = box_gradient(points)
    smooth = (np.linalg.norm(gradient, axis=1) > 0.999) & (np.abs(exact) > 0.05)
    assert (np.sum(normal[smooth] * gradient[smooth], axis=1) > np.cos(np.radians(6.0))).all()
