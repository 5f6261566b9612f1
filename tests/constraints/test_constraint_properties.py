"""Every constraint kind against the same properties: shapes, value = forward = evaluate's k,
Jacobians against finite differences, screened values exact without a cutoff, rows independent."""

import pytest
import torch

from redsdf.constraints import ConstraintSet, FieldConstraint, FunctionConstraint, JointLimits
from redsdf.fields import Box, Capsule, Plane, Sphere
from tests.helpers import MovingSphere, fd_jacobian

D = torch.float64
OFFSETS = torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.05, 0.02], [-0.1, 0.0, 0.1]], dtype=D)


def _points(s):
    """Two groups of three points moved by the state ``(B, 3)``: ``(B, 2, 3, 3)``."""
    return s[:, None, None, :] + torch.stack([OFFSETS, 2 * OFFSETS])[None]


def _points_and_jacobian(s):
    x = _points(s)
    return x, torch.eye(3, dtype=s.dtype).expand(*x.shape, 3)


def _relative(s, z):
    """The points relative to a moving origin ``z`` ``(B, 3)``."""
    return _points(s) - z[:, None, None, :]


RIGID = [Sphere((0.6, 0.5, 0.1), 0.2), Box((-0.5, 0.2, 0.0), (0.1, 0.2, 0.3)),
         Capsule((0.0, -0.6, 0.0), (0.3, -0.6, 0.2), 0.1), Plane((0.0, 0.0, 1.0), -0.5)]


def _cases():
    """name -> (constraint, external dimension)."""
    return {
        "joint limits": (JointLimits([-1.0, -2.0, -1.5], [1.0, 0.5, 1.5]), 0),
        "function": (FunctionConstraint(lambda s: torch.sin(s[:, :2]) * s[:, 2:], 2, 3), 0),
        "function with z": (FunctionConstraint(lambda s, z: (s - z).pow(2).sum(-1, keepdim=True), 1, 3,
                                               external_dim=3), 3),
        "rigid fields, min": (FieldConstraint(RIGID, _points, 0.05, 2, 3), 0),
        "rigid fields, softmin, closed-form points": (
            FieldConstraint(RIGID, _points, 0.05, 2, 3, reduce="softmin", temperature=0.02,
                            points_jacobian=_points_and_jacobian), 0),
        "rigid field, points relative to z": (FieldConstraint(Sphere((0.0, 0.0, 0.0), 0.2), _relative, 0.05, 2, 3,
                                                              reduce="softmin", external_dim=3), 3),
        "articulated field, spheres, distinct points": (
            FieldConstraint(MovingSphere(), _points, 0.05, 2, 3, reduce="softmin", temperature=0.02,
                            points_jacobian=_points_and_jacobian, radii=torch.full((2, 3), 0.01, dtype=D),
                            point_ids=torch.tensor([[0, 1, 1], [0, 1, 2]])), 2),
        "named set": (ConstraintSet({"limits": JointLimits([-1.0] * 3, [1.0] * 3),
                                     "body": FieldConstraint(MovingSphere(), _points, 0.05, 2, 3, reduce="softmin")}),
                      2),
    }


CASES = _cases()


@pytest.fixture(params=list(CASES))
def case(request):
    constraint, external = CASES[request.param]
    g = torch.Generator().manual_seed(0)
    s = 0.3 * torch.randn(4, constraint.state_dim, generator=g, dtype=D)
    z = 0.3 * torch.randn(4, external, generator=g, dtype=D) if external else None
    return constraint, s, z


def test_values_agree_and_have_the_documented_shapes(case):
    c, s, z = case
    ev = c.evaluate(s, z, with_z=z is not None)
    assert ev.k.shape == (4, c.dim) and ev.jac.shape == (4, c.dim, c.state_dim)
    torch.testing.assert_close(c(s, z), ev.k)
    torch.testing.assert_close(c.value(s, z), ev.k)
    torch.testing.assert_close(c.screened_value(s, z, cutoff=None), ev.k)
    if z is not None:
        assert ev.jac_z.shape == (4, c.dim, c.external_dim)


def test_jacobians_match_finite_differences(case):
    c, s, z = case
    ev = c.evaluate(s, z, with_z=z is not None)
    torch.testing.assert_close(ev.jac, fd_jacobian(lambda v: c(v, z), s), atol=1e-7, rtol=1e-6)
    if z is not None:
        torch.testing.assert_close(ev.jac_z, fd_jacobian(lambda v: c(s, v), z), atol=1e-7, rtol=1e-6)


def test_each_row_of_the_batch_depends_on_its_own_state_only(case):
    c, s, z = case
    alone = torch.cat([c(s[i:i + 1], None if z is None else z[i:i + 1]) for i in range(len(s))])
    torch.testing.assert_close(c(s, z), alone)
