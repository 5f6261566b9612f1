import igl
import numpy as np
import pytest
import trimesh

from redsdf import RedsdfError
from redsdf.data.generate import generate_mesh_dataset, oriented_box
from redsdf.data.labels import exact_signed_distance
from redsdf.data.meshes import load_mesh, validate_mesh
from redsdf.data.sampling import FAR, MID, NEAR, SURFACE, SamplingConfig
from tests.conftest import box_sdf


def test_box_labels_equal_the_analytic_sdf(box_mesh):
    points = np.random.default_rng(0).uniform(-1, 1, (5000, 3))
    distance, normal = exact_signed_distance(box_mesh, points)
    np.testing.assert_allclose(distance, box_sdf(points), atol=1e-9)
    eps = 1e-6
    fd = np.stack([(box_sdf(points + eps * e) - box_sdf(points - eps * e)) / (2 * eps) for e in np.eye(3)], axis=1)
    away_from_ridges = np.linalg.norm(fd, axis=1) > 0.999  # the SDF has kinks on the medial axis
    np.testing.assert_allclose(normal[away_from_ridges], fd[away_from_ridges], atol=1e-5)


def test_sphere_labels_equal_the_analytic_sdf_up_to_the_tessellation():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    points = np.random.default_rng(1).uniform(-2, 2, (5000, 3))
    distance, normal = exact_signed_distance(sphere, points)
    r = np.linalg.norm(points, axis=1)
    # a tessellated sphere lies between the inscribed and circumscribed spheres: sagitta < 0.2 mm
    np.testing.assert_allclose(distance, r - 0.5, atol=2.5e-4)
    # the exact normal is a facet's (or edge's) normal, within the facet angle (about 1 degree) of radial
    np.testing.assert_allclose(normal, points / r[:, None], atol=0.02)


def test_winding_number_keeps_signs_on_an_open_mesh():
    box = trimesh.creation.box(extents=(1, 1, 1))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)  # one triangle missing
    with pytest.warns(UserWarning, match="not watertight"):
        validate_mesh(open_box)
    inside = np.random.default_rng(2).uniform(-0.3, 0.3, (500, 3))
    distance, _ = exact_signed_distance(open_box, inside)
    assert (distance < 0).all()


def test_open_mesh_labels_keep_the_exact_magnitude():
    """igl scales a distance by 1 - 2w, w the winding number; on an open mesh w is fractional everywhere
    (an outside point sees the hole's solid angle). Where the closest point of the closed box is off the
    missing triangle (farther from its centroid than |d| plus the centroid's distance to its corners), the
    open box's distance is the closed box's."""
    box = trimesh.creation.box(extents=(1, 1, 1))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    hole = box.triangles[-1].mean(axis=0)
    reach = np.linalg.norm(box.triangles[-1] - hole, axis=1).max()
    points = np.random.default_rng(3).uniform(-2, 2, (4000, 3))
    distance, _ = exact_signed_distance(open_box, points)
    closed = box_sdf(points, center=(0, 0, 0), half=(0.5, 0.5, 0.5))
    off_hole = np.linalg.norm(points - hole, axis=1) > np.abs(closed) + reach
    assert off_hole.sum() > 1000
    np.testing.assert_allclose(distance[off_hole], closed[off_hole], atol=1e-12)
    unsigned = np.sqrt(igl.point_mesh_squared_distance(points, open_box.vertices, open_box.faces)[0])
    np.testing.assert_allclose(np.abs(distance), unsigned, atol=1e-12)


def test_generated_dataset_regions_and_labels(box_mesh):
    config = SamplingConfig(surface=500, near=2000, mid=1000, far=500, seed=3)
    data = generate_mesh_dataset(box_mesh, config, source="box", progress=False)
    assert len(data) == 4000
    for code, count in ((SURFACE, 500), (NEAR, 2000), (MID, 1000), (FAR, 500)):
        assert (data.region == code).sum() == count
    np.testing.assert_allclose(data.distance, np.where(data.region == SURFACE, 0.0, box_sdf(data.points)), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(data.normal, axis=1), 1.0, atol=1e-9)
    assert data.distance[data.region == FAR].min() > 0
    assert data.attrs["units"] == "m" and data.attrs["generator"]["near"] == 2000


def test_oriented_box_contains_the_mesh_and_is_tight(box_mesh):
    center, half, rot = oriented_box(box_mesh)
    local = (box_mesh.vertices - center) @ rot
    assert (np.abs(local) <= half + 1e-9).all()
    np.testing.assert_allclose(np.sort(half), [0.1, 0.15, 0.2], atol=1e-5)


@pytest.mark.parametrize("name", ["table", "shelf"])
def test_builtin_objects_are_watertight_and_sized(name):
    mesh = load_mesh(f"builtin:{name}")
    assert mesh.is_watertight and mesh.volume > 0
    extents = mesh.extents
    if name == "table":
        np.testing.assert_allclose(extents[:2], [1.2, 0.8], atol=1e-6)


def test_bad_meshes_raise_one_line_errors(tmp_path):
    with pytest.raises(RedsdfError, match="not found"):
        load_mesh(str(tmp_path / "missing.stl"))
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(b"\x00\x01 not a mesh at all")
    with pytest.raises(RedsdfError):
        load_mesh(str(garbage))
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    with pytest.raises(RedsdfError):
        load_mesh(str(empty))
    with pytest.raises(RedsdfError, match="unknown builtin"):
        load_mesh("builtin:sofa")
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [2, 0, 0]], faces=[[0, 1, 2]], process=False)
    with pytest.raises(RedsdfError, match="degenerate"):
        validate_mesh(flat)


def test_bad_sampling_options_are_refused():
    with pytest.raises(RedsdfError):
        SamplingConfig(near=-1)
    with pytest.raises(RedsdfError):
        SamplingConfig(near_sigma=1.0, mid_max=0.5)


def test_the_mesh_hash_ignores_vertex_and_face_order_but_not_geometry():
    from redsdf.data.meshes import mesh_hash
    box = trimesh.creation.box((0.4, 0.3, 0.2))
    order = np.random.default_rng(0).permutation(len(box.vertices))
    renumbered = np.argsort(order)[box.faces]
    shuffled = trimesh.Trimesh(box.vertices[order], np.roll(renumbered[::-1], 1, axis=1), process=False)
    assert mesh_hash(shuffled) == mesh_hash(box)
    assert mesh_hash(trimesh.Trimesh(box.vertices.astype(np.float32), box.faces, process=False)) == mesh_hash(box)
    moved = box.copy()
    moved.vertices[0] += 1e-5
    flipped = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    assert mesh_hash(moved) != mesh_hash(box) and mesh_hash(flipped) != mesh_hash(box)
