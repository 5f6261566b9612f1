"""Padded point layouts: each distinct point is evaluated once, with the same values and Jacobians."""

import pytest
import torch

from redsdf.constraints import FieldConstraint
from redsdf.constraints.distinct import DistinctPoints, distinct_points
from redsdf.errors import RedsdfError
from redsdf.fields import KinematicReDSDF, NativePrecision, NetworkConfig
from redsdf.fields.base import DistanceField
from redsdf.fields.kinematic import link_priors
from redsdf.fields.primitives import Sphere
from tests.helpers import MovingSphere, fd_jacobian

# 2 groups of 4 slots: group 0 holds points 0, 1, 2 and repeats 0; group 1 holds 3 and repeats it
IDS = torch.tensor([[0, 1, 2, 0], [3, 3, 3, 3]])
OFFSETS = torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.05, 0.02], [-0.1, 0.0, 0.1], [0.05, -0.2, 0.3]], dtype=torch.float64)


def _padded_points(s):
    """Points (B, 2, 4, 3) moved by the state (B, 3), laid out as IDS, and their Jacobian."""
    x = s[:, None, None, :] + OFFSETS[IDS][None]
    return x, torch.eye(3, dtype=s.dtype).expand(*x.shape, 3)


class CountingSphere(DistanceField):
    """``Sphere((0.5, 0.2, 0.1), 0.1)`` by autograd, recording how many points each call evaluates."""

    def __init__(self):
        super().__init__()
        self.sphere = Sphere((0.5, 0.2, 0.1), 0.1)
        self.calls: list[int] = []

    def distance(self, x, q=None):
        self.calls.append(x[..., 0].numel())
        return self.sphere.distance(x)


class WithoutPoses(DistanceField):
    """``field`` through ``distance(x, q)`` only, hiding its link poses."""

    def __init__(self, field):
        super().__init__()
        self.field = field
        self.q_dim = field.q_dim

    def distance(self, x, q=None):
        return self.field.distance(x, q)


def test_layout_takes_each_distinct_point_once_and_spreads_it_back():
    points = DistinctPoints(IDS)
    assert points.count == 4 and points.group.tolist() == [0, 0, 0, 1]
    x, _ = _padded_points(torch.zeros(2, 3, dtype=torch.float64))
    distinct = points.gather(x)
    assert distinct.shape == (2, 4, 3)
    torch.testing.assert_close(points.to_slots(distinct), x)
    # the same id in two groups is two points: each group keeps its own
    assert DistinctPoints(torch.tensor([[5, 5], [5, 6]])).count == 3


def test_field_constraint_evaluates_distinct_points_only_with_the_same_rows_and_jacobian():
    s = torch.tensor([[0.3, 0.1, 0.0], [0.6, 0.3, 0.2]], dtype=torch.float64)
    counting = CountingSphere()
    kwargs = dict(margin=0.05, groups=2, state_dim=3, reduce="softmin", temperature=0.02,
                  points_jacobian=_padded_points)
    every = FieldConstraint(Sphere((0.5, 0.2, 0.1), 0.1), lambda s: _padded_points(s)[0], **kwargs)
    once = FieldConstraint(counting, lambda s: _padded_points(s)[0], point_ids=IDS, **kwargs)
    a, b = every.evaluate(s), once.evaluate(s)
    assert counting.calls == [2 * 4]  # B = 2 states x 4 distinct points, not 2 x 8 slots
    torch.testing.assert_close(b.k, a.k, rtol=0, atol=1e-15)
    torch.testing.assert_close(b.jac, a.jac, rtol=0, atol=1e-15)
    torch.testing.assert_close(once(s), every(s), rtol=0, atol=1e-15)


def test_articulated_constraint_with_point_ids_matches_every_slot():
    s = torch.tensor([[0.4, 0.2, 0.1]], dtype=torch.float64)
    z = torch.tensor([[0.1, -0.1]], dtype=torch.float64)
    kwargs = dict(margin=0.05, groups=2, state_dim=3, reduce="softmin", temperature=0.02,
                  points_jacobian=_padded_points)
    every = FieldConstraint(MovingSphere(), lambda s: _padded_points(s)[0], **kwargs)
    once = FieldConstraint(MovingSphere(), lambda s: _padded_points(s)[0], point_ids=IDS, **kwargs)
    a, b = every.evaluate(s, z, with_z=True), once.evaluate(s, z, with_z=True)
    for name in ("k", "jac", "jac_z"):
        torch.testing.assert_close(getattr(b, name), getattr(a, name), rtol=0, atol=1e-14)
    assert once.distinct.count == 4


def test_a_kinematic_field_runs_its_kinematics_per_group_with_the_same_rows_and_jacobians():
    """The poses path (one FK per group, the link networks at the distinct points) against the
    plain ``distance(x, q)`` path of the same field, and ``dk/dz`` against finite differences."""
    from redsdf.kinematics import load_robot

    panda = load_robot("panda_arm")
    torch.manual_seed(0)
    field = KinematicReDSDF([0.0, 0.0, 0.5], 1.0, 7, {"robot": "panda_arm", **link_priors(panda)},
                            network=NetworkConfig(link_hidden=16, link_layers=2))
    torch.nn.init.normal_(field.distance_head[-1].weight, std=0.3)
    posed = NativePrecision(KinematicReDSDF(**field.config).double())
    posed.field.load_state_dict(field.state_dict())
    assert posed.has_link_poses and not WithoutPoses(posed).has_link_poses
    kwargs = dict(margin=0.05, groups=2, state_dim=3, reduce="softmin", temperature=0.02, point_ids=IDS,
                  points_jacobian=_padded_points)
    fast = FieldConstraint(posed, lambda s: _padded_points(s)[0], **kwargs)
    plain = FieldConstraint(WithoutPoses(posed), lambda s: _padded_points(s)[0], **kwargs)
    s = torch.tensor([[0.3, 0.1, 0.6]], dtype=torch.float64)
    z = panda.home.double()[None] + 0.1
    a, b = plain.evaluate(s, z, with_z=True), fast.evaluate(s, z, with_z=True)
    for name in ("k", "jac", "jac_z"):
        torch.testing.assert_close(getattr(b, name), getattr(a, name), rtol=1e-10, atol=1e-12)
    fd_z = fd_jacobian(lambda v: fast(s, v), z)
    torch.testing.assert_close(b.jac_z, fd_z, atol=1e-6, rtol=1e-5)


def test_point_ids_of_the_wrong_shape_are_refused():
    with pytest.raises(RedsdfError, match=r"point_ids must be an integer tensor of shape \(G, P\) with G=3"):
        distinct_points(IDS, 3)
    with pytest.raises(RedsdfError, match="integer tensor"):
        distinct_points(IDS.double(), 2)
    short = FieldConstraint(Sphere(), lambda s: _padded_points(s)[0][:, :, :3], 0.05, 2, 3, point_ids=IDS)
    with pytest.raises(RedsdfError, match="one id per point slot") as err:
        short(torch.zeros(1, 3, dtype=torch.float64))
    assert "\n" not in str(err.value)
