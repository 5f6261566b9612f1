"""Field arguments of the tasks, the builtin loader, the exact audit and the articulated constraint."""

import numpy as np
import pytest
import torch
import trimesh

import redsdf
from redsdf.envs import HRIEnv, ShelfEnv
from redsdf.envs.analytic import table_boxes
from redsdf.envs.audit import LinkSet, MeshAudit, StaticMesh, disc_room_distance
from redsdf.envs.constraints import ArticulatedFieldConstraint
from redsdf.errors import RedsdfError
from redsdf.fields import io
from redsdf.fields.base import DistanceField
from redsdf.kinematics import load_robot


def test_a_field_file_of_another_object_is_refused(tiny_table_field, human_spheres):
    with pytest.raises(RedsdfError, match="not of builtin:shelf") as err:
        ShelfEnv(shelf_field=tiny_table_field)
    assert "\n" not in str(err.value)
    with pytest.raises(RedsdfError, match="not of human"):
        HRIEnv(table_field=table_boxes(), human_field=tiny_table_field)


def test_missing_builtin_field_names_the_file_and_the_command(tmp_path, monkeypatch):
    monkeypatch.setattr(io, "BUILTIN_DIR", tmp_path)
    with pytest.raises(RedsdfError, match="pretrained.py --only human") as err:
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


def test_disc_room_distance():
    assert disc_room_distance(np.array([0.5, 2.0]), 0.2, (4.0, 4.0), np.array([2.0, 2.0]), 0.3) == pytest.approx((0.3, "wall"))
    d, what = disc_room_distance(np.array([2.0, 1.0]), 0.2, (4.0, 4.0), np.array([2.0, 1.6]), 0.3)
    assert what == "obstacle" and d == pytest.approx(0.1)


class MovingSphere(DistanceField):
    """A sphere of radius 0.1 whose centre is the configuration: d(x, q) = |x - (q0, q1, 0)| - 0.1."""

    q_dim = 2

    def distance(self, x, q=None):
        centre = torch.cat([q, torch.zeros_like(q[..., :1])], dim=-1)
        return torch.linalg.vector_norm(x - centre, dim=-1) - 0.1


def test_articulated_constraint_jacobians_match_finite_differences():
    offsets = torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.05, 0.02], [-0.1, 0.0, 0.1]], dtype=torch.float64)

    def points(s):  # 2 groups of 3 points moved by the state (B, 3)
        x = s[:, None, None, :] + torch.stack([offsets, 2 * offsets])[None]
        return x, torch.eye(3, dtype=s.dtype).expand(*x.shape, 3)

    c = ArticulatedFieldConstraint(MovingSphere(), points, margin=0.05, groups=2, state_dim=3, temperature=0.02)
    s = torch.tensor([[0.4, 0.2, 0.1]], dtype=torch.float64)
    z = torch.tensor([[0.1, -0.1]], dtype=torch.float64)
    ev = c.evaluate(s, z, with_z=True)
    h = 1e-6
    fd_s = torch.stack([(c(s + h * e, z) - c(s - h * e, z)) / (2 * h) for e in torch.eye(3, dtype=s.dtype)], -1)
    fd_z = torch.stack([(c(s, z + h * e) - c(s, z - h * e)) / (2 * h) for e in torch.eye(2, dtype=s.dtype)], -1)
    torch.testing.assert_close(ev.k, c(s, z))
    torch.testing.assert_close(ev.jac, fd_s, atol=1e-7, rtol=1e-6)
    torch.testing.assert_close(ev.jac_z, fd_z, atol=1e-7, rtol=1e-6)
    radii = torch.tensor([[0.01, 0.02, 0.03], [0.0, 0.05, 0.0]], dtype=torch.float64)
    spheres = ArticulatedFieldConstraint(MovingSphere(), points, margin=0.05, groups=2, state_dim=3,
                                         temperature=0.02, radii=radii)
    same = ArticulatedFieldConstraint(MovingSphere(), points, margin=0.05, groups=2, state_dim=3,
                                      temperature=0.02, radii=torch.full((2, 3), 0.02, dtype=torch.float64))
    torch.testing.assert_close(same(s, z), c(s, z) + 0.02)  # one radius for all: the row moves by it
    fd_s = torch.stack([(spheres(s + h * e, z) - spheres(s - h * e, z)) / (2 * h) for e in torch.eye(3, dtype=s.dtype)], -1)
    torch.testing.assert_close(spheres.evaluate(s, z).jac, fd_s, atol=1e-7, rtol=1e-6)
    with pytest.raises(RedsdfError, match="radii must have shape"):
        ArticulatedFieldConstraint(MovingSphere(), points, margin=0.05, groups=2, state_dim=3, radii=radii[:1])


def test_look_ahead_keeps_the_margin_from_where_the_body_will_be():
    """One point per group, so the soft-min is the distance itself: a sphere closing at speed v
    straight on a point adds τ v (d(x, z + τ ż) = d - τ v exactly); one moving away adds nothing."""
    tau = 0.2

    def points(s):  # group 0 at the state, group 1 0.5 m further along x
        x = torch.stack([s, s + torch.tensor([0.5, 0.0, 0.0], dtype=s.dtype)], dim=1)[:, :, None, :]
        return x, torch.eye(3, dtype=s.dtype).expand(*x.shape, 3)

    c = ArticulatedFieldConstraint(MovingSphere(), points, margin=0.05, groups=2, state_dim=3, look_ahead=tau)
    assert c.external_dim == 4  # [centre (2), its velocity (2)]
    s = torch.tensor([[0.4, 0.0, 0.0]], dtype=torch.float64)
    z = torch.tensor([[0.7, 0.0, -1.5, 0.0]], dtype=torch.float64)  # between the groups, moving to group 0
    still = ArticulatedFieldConstraint(MovingSphere(), points, margin=0.05, groups=2, state_dim=3)
    now = still(s, z[:, :2])
    torch.testing.assert_close(c(s, z), now + torch.tensor([[tau * 1.5, 0.0]], dtype=torch.float64))
    future = z[:, :2] + tau * z[:, 2:]
    torch.testing.assert_close(c(s, z)[:, 0], still(s, future)[:, 0])
    # dk/dż is exact: finite differences in the velocity part of z
    ev = c.evaluate(s, z, with_z=True)
    h = 1e-6
    fd = torch.stack([(c(s, z + h * e) - c(s, z - h * e)) / (2 * h) for e in torch.eye(4, dtype=s.dtype)[2:]], -1)
    torch.testing.assert_close(ev.jac_z[..., 2:], fd, atol=1e-7, rtol=1e-6)
    torch.testing.assert_close(ev.jac, still.evaluate(s, z[:, :2]).jac)
    with pytest.raises(RedsdfError, match="look_ahead"):
        ArticulatedFieldConstraint(MovingSphere(), points, margin=0.05, groups=2, state_dim=3, look_ahead=-1.0)
