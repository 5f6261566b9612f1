"""Field arguments of the tasks, the builtin loader and the exact audit."""

import numpy as np
import pytest
import torch
import trimesh

import redsdf
from redsdf.envs import HRIEnv, ShelfEnv
from redsdf.envs.analytic import table_boxes
from redsdf.envs.audit import LinkSet, MeshAudit, StaticMesh, disc_room_distance
from redsdf.errors import RedsdfError
from redsdf.fields import io
from redsdf.kinematics import load_robot


def test_a_field_file_of_another_object_is_refused(tiny_table_field, human_spheres):
    with pytest.raises(RedsdfError, match="not of builtin:shelf") as err:
        ShelfEnv(shelf_field=tiny_table_field)
    assert "\n" not in str(err.value)
    with pytest.raises(RedsdfError, match="not of human"):
        HRIEnv(table_field=table_boxes(), human_field=tiny_table_field)


def test_missing_builtin_field_names_the_file_and_the_command(tmp_path, monkeypatch):
    monkeypatch.setattr(io, "BUILTIN_DIR", tmp_path)
    with pytest.raises(RedsdfError, match="benchmarks.pretrained --only human") as err:
        redsdf.load_field("builtin:human")
    assert str(tmp_path / "human.pt") in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(RedsdfError, match="unknown pretrained field"):
        redsdf.load_field("builtin:chair")


def test_builtin_field_loads_from_the_assets_folder(tiny_table_field, tmp_path, monkeypatch):
    (tmp_path / "table.pt").write_bytes(open(tiny_table_field, "rb").read())
    monkeypatch.setattr(io, "BUILTIN_DIR", tmp_path)
    assert redsdf.load_field("builtin:table").metadata["object"] == "builtin:table"


def _place(mesh: trimesh.Trimesh, offset) -> trimesh.Trimesh:
    return mesh.copy().apply_translation(offset)


def test_audit_distance_matches_boxes_and_a_robot_link_at_known_distance():
    cube = trimesh.creation.box((0.2, 0.2, 0.2))
    links = LinkSet({"a": cube}, ["a"])
    links.place(np.eye(4)[None])
    audit = MeshAudit(links, [StaticMesh(_place(cube, (0.35, 0.1, 0.0)), "b")], margin=0.2)
    result = audit.check()
    assert result.exact_distance == pytest.approx(0.15, abs=1e-9)
    assert not result.contact and result.margin_violation and result.closest == ("a", "b")
    # the Panda's base link against a wall whose face lies 0.1 m beyond the link's largest x
    panda = load_robot("panda_arm")
    base = panda.collision_meshes["panda_link0"]
    wall = _place(trimesh.creation.box((0.5, 2.0, 2.0)), (base.vertices[:, 0].max() + 0.1 + 0.25, 0.0, 0.0))
    robot = LinkSet({"panda_link0": base}, panda.link_names)
    robot.place(panda.fk(panda.home.double()).numpy())
    assert MeshAudit(robot, [StaticMesh(wall, "wall")]).check().exact_distance == pytest.approx(0.1, abs=1e-9)
    hit = MeshAudit(robot, [StaticMesh(_place(wall, (-0.15, 0.0, 0.0)), "wall")]).check()
    assert hit.contact and hit.exact_distance == 0.0


def test_the_motion_bound_holds_every_vertex_and_is_tight_for_a_turn_about_the_centre():
    mesh = trimesh.creation.box((0.3, 0.1, 0.05))
    links = LinkSet({"a": mesh}, ["a"])
    links.place(np.eye(4)[None])
    centres, rotations, radius = links.centres.copy(), links.rotations.copy(), links.radii[0]
    turn = trimesh.transformations.rotation_matrix(0.4, [0.0, 0.0, 1.0], point=centres[0])
    links.place(turn[None])
    assert links.motion_bounds(centres, rotations)[0] == pytest.approx(2 * np.sin(0.2) * radius, abs=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(20):
        pose = trimesh.transformations.random_rotation_matrix(rng.uniform(size=3))
        pose[:3, 3] = rng.normal(0.0, 0.1, 3)
        links.place(pose[None])
        moved = np.linalg.norm(trimesh.transform_points(mesh.vertices, pose) - mesh.vertices, axis=1).max()
        assert moved <= links.motion_bounds(centres, rotations)[0] + 1e-12


def test_the_audit_reuses_what_it_knows_without_changing_the_answer(monkeypatch):
    from redsdf.envs import audit as audit_module

    panda = load_robot("panda_arm")
    obstacles = [StaticMesh(_place(trimesh.creation.box((0.6, 1.0, 0.4)), (0.65, 0.0, 0.2)), "table"),
                 StaticMesh(_place(trimesh.creation.box((0.1, 0.1, 0.3)), (0.4, 0.0, 0.55)), "post")]
    links = LinkSet(panda.collision_meshes, panda.link_names)
    remembering = MeshAudit(links, obstacles)
    calls = {"fcl": 0}
    exact = audit_module._exact

    def counted(a, b):
        calls["fcl"] += 1
        return exact(a, b)

    monkeypatch.setattr(audit_module, "_exact", counted)
    rng = np.random.default_rng(3)
    q = panda.home.double().numpy()
    path = [q]
    for _ in range(30):  # a walk of small steps, a far jump, a repeat
        path.append(np.clip(path[-1] + rng.normal(0.0, 0.08, q.shape), *(v.numpy() for v in panda.joint_limits)))
    far = panda.sample_configurations(1, torch.Generator().manual_seed(0), dtype=torch.float64)[0].numpy()
    path += [far, path[-1], path[-1]]
    contacts, used, fresh_calls = 0, [], 0
    for configuration in path:
        links.place(panda.fk(configuration).numpy())
        before = calls["fcl"]
        result = remembering.check()
        used.append(calls["fcl"] - before)
        before = calls["fcl"]
        fresh = MeshAudit(links, obstacles).check()
        fresh_calls += calls["fcl"] - before
        assert result.exact_distance == pytest.approx(fresh.exact_distance, abs=1e-12)
        assert result.contact == fresh.contact and result.closest == fresh.closest
        contacts += result.contact
    assert used[-1] == 0 and sum(used) < fresh_calls
    assert 0 < contacts < len(path)


def test_disc_room_distance():
    d, what = disc_room_distance(np.array([0.5, 2.0]), 0.2, (4.0, 4.0), np.array([2.0, 2.0]), 0.3)
    assert what == "wall" and d == pytest.approx(0.3)
    d, what = disc_room_distance(np.array([2.0, 1.0]), 0.2, (4.0, 4.0), np.array([2.0, 1.6]), 0.3)
    assert what == "obstacle" and d == pytest.approx(0.1)
