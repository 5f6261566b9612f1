"""Constraint values and Jacobians: closed forms, torch.func defaults and field chains vs finite differences."""

import math

import pytest
import torch

from redsdf.constraints import (
    ConstraintSet,
    FieldConstraint,
    FunctionConstraint,
    JointLimits,
    box_obstacle,
    capsule_obstacle,
    plane_obstacle,
    sphere_obstacle,
)
from redsdf.errors import RedsdfError
from redsdf.fields import Sphere

D = torch.float64


def arm_points(s: torch.Tensor) -> torch.Tensor:
    """A planar 3-link arm lifted to 3-D: 3 groups (links) of 4 points each, (B, 3, 4, 3)."""
    angles = torch.cumsum(s, dim=-1)
    seg = 0.4 * torch.stack([torch.cos(angles), torch.sin(angles)], dim=-1)  # (B, 3, 2)
    joints = torch.cat([torch.zeros_like(seg[:, :1]), torch.cumsum(seg, dim=1)], dim=1)  # (B, 4, 2)
    t = torch.linspace(0.0, 1.0, 4, dtype=s.dtype)[:, None]
    pts = joints[:, :-1, None] + t * seg[:, :, None]  # (B, 3, 4, 2)
    height = 0.1 + 0.05 * torch.sin(s[:, :, None]).expand_as(pts[..., 0])
    return torch.cat([pts, height.unsqueeze(-1)], dim=-1)


OBSTACLES = {
    "sphere": lambda **kw: sphere_obstacle((0.6, 0.5, 0.1), 0.2, **kw),
    "box": lambda **kw: box_obstacle((-0.5, 0.6, 0.0), (0.15, 0.2, 0.3), **kw),
    "capsule": lambda **kw: capsule_obstacle((0.2, -0.7, 0.0), (0.8, -0.4, 0.3), 0.1, **kw),
    "plane": lambda **kw: plane_obstacle((0.0, 0.3, 1.0), -0.2, **kw),
}


def test_joint_limits_value_and_closed_form_jacobian(fd):
    c = JointLimits([-1.0, -2.0], [1.0, 0.5], state_dim=3, indices=[2, 0])
    s = torch.tensor([[0.3, 9.0, -0.5], [-1.5, 0.0, 2.0]], dtype=D)
    k = c(s)
    assert torch.allclose(k[0], torch.tensor([-1.5, -0.2, -0.5, -2.3], dtype=D))
    assert (k[1] > 0).tolist() == [True, False, False, False]
    assert torch.allclose(c.jacobian(s), fd(c, s))
    assert torch.count_nonzero(c.curvature(s, torch.ones_like(s))) == 0


@pytest.mark.parametrize("lower, upper", [([0.0], [0.0]), ([0.0, 1.0], [1.0]), ([float("nan")], [1.0])])
def test_joint_limits_reject_bad_limits(lower, upper):
    with pytest.raises(RedsdfError):
        JointLimits(lower, upper)


def test_function_constraint_jacobians_match_finite_differences(fd):
    def fn(s, z):
        return torch.stack([(s[:, :2] - z).pow(2).sum(-1) - 0.3, torch.sin(s[:, 0] * s[:, 2]) + z[:, 1]], dim=-1)

    c = FunctionConstraint(fn, dim=2, state_dim=3, external_dim=2)
    s, z = torch.randn(5, 3, dtype=D), torch.randn(5, 2, dtype=D)
    ev = c.evaluate(s, z, with_z=True)
    assert torch.allclose(ev.k, fn(s, z))
    assert torch.allclose(ev.jac, fd(lambda x: fn(x, z), s), atol=1e-8)
    assert torch.allclose(ev.jac_z, fd(lambda x: fn(s, x), z), atol=1e-8)
    assert torch.allclose(c.jacobian_z(s, z), ev.jac_z)


def test_function_constraint_closed_form_jacobian_is_used():
    c = FunctionConstraint(lambda s: s**2, 2, 2, jacobian_fn=lambda s: torch.diag_embed(2 * s))
    s = torch.randn(3, 2, dtype=D)
    assert torch.allclose(c.jacobian(s), torch.diag_embed(2 * s))


@pytest.mark.parametrize("name", list(OBSTACLES))
@pytest.mark.parametrize("reduce", ["min", "softmin"])
def test_field_constraint_jacobian_matches_finite_differences(name, reduce, fd):
    torch.manual_seed(0)
    c = OBSTACLES[name](points=arm_points, margin=0.05, groups=3, state_dim=3, reduce=reduce, temperature=0.02)
    s = torch.rand(6, 3, dtype=D) * 2 * math.pi
    ev = c.evaluate(s)
    assert ev.k.shape == (6, 3) and ev.jac.shape == (6, 3, 3)
    assert torch.allclose(ev.k, c(s))
    assert torch.allclose(ev.jac, fd(c, s), atol=1e-6)


def test_softmin_is_smooth_and_conservative():
    field = Sphere((0.5, 0.5, 0.1), 0.2)
    hard = FieldConstraint(field, arm_points, 0.05, groups=3, state_dim=3, reduce="min")
    soft = FieldConstraint(field, arm_points, 0.05, groups=3, state_dim=3, reduce="softmin", temperature=0.01)
    s = torch.rand(200, 3, dtype=D) * 2 * math.pi
    gap = soft(s) - hard(s)
    assert (gap >= -1e-12).all() and (gap <= 0.01 * math.log(4) + 1e-12).all()


def test_several_fields_and_closed_form_points_jacobian_agree_with_default(fd):
    fields = [Sphere((0.6, 0.5, 0.1), 0.2), Sphere((-0.4, 0.2, 0.0), 0.1)]

    def points_and_jacobian(s):
        x = arm_points(s)
        jac = torch.func.vmap(torch.func.jacfwd(lambda q: arm_points(q[None])[0]))(s)
        return x, jac

    default = FieldConstraint(fields, arm_points, 0.05, groups=3, state_dim=3)
    closed = FieldConstraint(fields, arm_points, 0.05, groups=3, state_dim=3, points_jacobian=points_and_jacobian)
    s = torch.randn(4, 3, dtype=D)
    assert default.dim == 6
    assert torch.allclose(default.jacobian(s), closed.jacobian(s))
    assert torch.allclose(closed.jacobian(s), fd(closed, s), atol=1e-6)
    second = torch.linalg.vector_norm(arm_points(s) - fields[1].center, dim=-1) - 0.1
    assert torch.allclose(default(s)[:, 3:], 0.05 - second.amin(-1))


def test_field_with_own_gradient_is_called_through_the_protocol():
    calls = []

    class ClosedFormSphere(Sphere):
        def distance_and_gradient(self, x, q=None, create_graph=False):
            calls.append(x.shape)
            diff = x - self.center
            norm = torch.linalg.vector_norm(diff, dim=-1)
            return norm - self.radius, diff / norm.unsqueeze(-1)

    plain = FieldConstraint(Sphere((0.6, 0.5, 0.1), 0.2), arm_points, 0.0, groups=3, state_dim=3)
    own = FieldConstraint(ClosedFormSphere((0.6, 0.5, 0.1), 0.2), arm_points, 0.0, groups=3, state_dim=3)
    s = torch.randn(4, 3, dtype=D)
    assert torch.allclose(own.jacobian(s), plain.jacobian(s))
    assert len(calls) == 1


def test_moving_obstacle_jacobian_in_external_state(fd):
    def points(s, z):
        return torch.cat([s[:, :2] - z, torch.zeros_like(s[:, :1])], dim=-1)[:, None]

    c = FieldConstraint(Sphere((0.0, 0.0, 0.0), 0.3), points, 0.1, groups=1, state_dim=3, external_dim=2)
    s, z = torch.randn(5, 3, dtype=D), torch.randn(5, 2, dtype=D)
    ev = c.evaluate(s, z, with_z=True)
    assert torch.allclose(ev.jac, fd(lambda x: c(x, z), s), atol=1e-7)
    assert torch.allclose(ev.jac_z, fd(lambda x: c(s, x), z), atol=1e-7)
    assert torch.allclose(ev.jac[..., :2], -ev.jac_z)


def test_constraint_set_stacks_rows_and_pads_external_jacobian():
    limits = JointLimits([-1.0, -1.0], [1.0, 1.0])
    moving = FunctionConstraint(lambda s, z: (s - z).pow(2).sum(-1, keepdim=True) - 0.1, 1, 2, external_dim=2)
    both = ConstraintSet([limits, moving])
    s, z = torch.randn(3, 2, dtype=D), torch.randn(3, 2, dtype=D)
    ev = both.evaluate(s, z, with_z=True)
    assert ev.k.shape == (3, 5) and ev.jac.shape == (3, 5, 2) and ev.jac_z.shape == (3, 5, 2)
    assert torch.allclose(ev.k, torch.cat([limits(s), moving(s, z)], -1))
    assert torch.count_nonzero(ev.jac_z[:, :4]) == 0
    assert torch.allclose(ev.jac_z[:, 4:], moving.jacobian_z(s, z))


def test_constraint_set_names_its_members_and_their_rows():
    limits = JointLimits([-1.0, -1.0], [1.0, 1.0])
    wall = FunctionConstraint(lambda s: s[:, :1] - 0.5, 1, 2)
    both = ConstraintSet({"limits": limits, "wall": wall})
    s = torch.randn(3, 2, dtype=D)
    k = both(s)
    assert both.names == ("limits", "wall") and "wall" in both and both["wall"] is wall
    assert both.rows("limits") == slice(0, 4) and both.rows("wall") == slice(4, 5)
    torch.testing.assert_close(k[:, both.rows("wall")], wall(s))
    assert both.row_names() == ["limits[0]", "limits[1]", "limits[2]", "limits[3]", "wall"]
    only = both.select(["wall"])
    assert only.names == ("wall",) and only.dim == 1
    torch.testing.assert_close(both.screened_value(s), k)
    assert ConstraintSet([limits, wall]).names == ("0", "1")
    with pytest.raises(RedsdfError, match="no constraint named 'table': this set has limits, wall"):
        both.rows("table")
    with pytest.raises(RedsdfError, match="a list of names"):
        both.select("wall")
    with pytest.raises(RedsdfError, match="non-empty strings"):
        ConstraintSet({"": wall})


def test_curvature_is_the_second_directional_derivative():
    c = FieldConstraint(Sphere((0.6, 0.5, 0.1), 0.2), arm_points, 0.05, groups=3, state_dim=3, reduce="softmin")
    s, v = torch.randn(4, 3, dtype=D), torch.randn(4, 3, dtype=D)
    h = 1e-4
    second = (c(s + h * v) - 2 * c(s) + c(s - h * v)) / h**2
    assert torch.allclose(c.curvature(s, v), second, atol=1e-4)


def test_bad_inputs_raise_clear_errors():
    c = JointLimits([-1.0, -1.0], [1.0, 1.0])
    with pytest.raises(RedsdfError, match=r"s\[None\]"):
        c(torch.zeros(2))
    with pytest.raises(RedsdfError, match="shape"):
        c(torch.zeros(4, 3))
    with pytest.raises(RedsdfError, match="NaN"):
        c(torch.tensor([[0.0, float("nan")]]))
    moving = FunctionConstraint(lambda s, z: s - z, 2, 2, external_dim=2)
    with pytest.raises(RedsdfError, match="external state"):
        moving(torch.zeros(1, 2))
    with pytest.raises(RedsdfError, match="batch size"):
        moving(torch.zeros(2, 2), torch.zeros(3, 2))
    with pytest.raises(RedsdfError, match="expected"):
        FunctionConstraint(lambda s: s, 3, 2)(torch.zeros(1, 2))
    with pytest.raises(RedsdfError, match="state dimension"):
        ConstraintSet([c, JointLimits([-1.0], [1.0])])
    with pytest.raises(RedsdfError, match="points returned"):
        FieldConstraint(Sphere(), lambda s: s, 0.1, groups=1, state_dim=3)(torch.zeros(2, 3))
    with pytest.raises(RedsdfError, match="reduce"):
        FieldConstraint(Sphere(), arm_points, 0.1, groups=3, state_dim=3, reduce="mean")


def test_sphere_radii_keep_the_whole_sphere_margin_away(fd):
    """With radii, each point is a sphere's centre: against a plane, the hard-min row is
    margin - min_p (height_p - r_p) exactly, and the Jacobian is that of the centres."""
    radii = torch.tensor([[0.01, 0.02, 0.03, 0.04]], dtype=D).expand(3, 4)
    plane = plane_obstacle((0.0, 0.0, 1.0), 0.0, points=arm_points, margin=0.05, groups=3, state_dim=3, radii=radii)
    plain = plane_obstacle((0.0, 0.0, 1.0), 0.0, points=arm_points, margin=0.05, groups=3, state_dim=3)
    s = torch.rand(5, 3, dtype=D) * 2 * math.pi
    height = arm_points(s)[..., 2]
    torch.testing.assert_close(plane(s), 0.05 - (height - radii).amin(-1))
    assert torch.allclose(plane.jacobian(s), fd(plane, s), atol=1e-6)
    with pytest.raises(RedsdfError, match="radii must be a tensor of shape"):
        plane_obstacle((0.0, 0.0, 1.0), 0.0, points=arm_points, margin=0.05, groups=3, state_dim=3,
                       radii=radii[:2])
    assert plain(s).shape == plane(s).shape
