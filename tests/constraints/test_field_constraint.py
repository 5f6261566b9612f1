"""FieldConstraint on an articulated field: the configuration as external state, exact Jacobians, look-ahead."""

import pytest
import torch

from redsdf.constraints import ConstraintSet, FieldConstraint
from redsdf.errors import RedsdfError
from redsdf.fields import Sphere
from tests.helpers import MovingSphere, fd_jacobian


def _on_sphere(points, **kwargs) -> FieldConstraint:
    """Two groups of points kept 5 cm from :class:`MovingSphere`; ``points(s) -> (x, dx/ds)``."""
    return FieldConstraint(MovingSphere(), lambda s: points(s)[0], 0.05, 2, 3, reduce="softmin",
                           points_jacobian=points, **kwargs)


def test_articulated_constraint_jacobians_match_finite_differences():
    offsets = torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.05, 0.02], [-0.1, 0.0, 0.1]], dtype=torch.float64)

    def points(s):  # 2 groups of 3 points moved by the state (B, 3)
        x = s[:, None, None, :] + torch.stack([offsets, 2 * offsets])[None]
        return x, torch.eye(3, dtype=s.dtype).expand(*x.shape, 3)

    c = _on_sphere(points, temperature=0.02)
    s = torch.tensor([[0.4, 0.2, 0.1]], dtype=torch.float64)
    z = torch.tensor([[0.1, -0.1]], dtype=torch.float64)
    ev = c.evaluate(s, z, with_z=True)
    fd_s = fd_jacobian(lambda v: c(v, z), s)
    fd_z = fd_jacobian(lambda v: c(s, v), z)
    torch.testing.assert_close(ev.k, c(s, z))
    torch.testing.assert_close(ev.jac, fd_s, atol=1e-7, rtol=1e-6)
    torch.testing.assert_close(ev.jac_z, fd_z, atol=1e-7, rtol=1e-6)
    radii = torch.tensor([[0.01, 0.02, 0.03], [0.0, 0.05, 0.0]], dtype=torch.float64)
    spheres = _on_sphere(points, temperature=0.02, radii=radii)
    same = _on_sphere(points, temperature=0.02, radii=torch.full((2, 3), 0.02, dtype=torch.float64))
    torch.testing.assert_close(same(s, z), c(s, z) + 0.02)  # one radius for all: the row moves by it
    fd_s = fd_jacobian(lambda v: spheres(v, z), s)
    torch.testing.assert_close(spheres.evaluate(s, z).jac, fd_s, atol=1e-7, rtol=1e-6)
    with pytest.raises(RedsdfError, match="radii must be a tensor of shape"):
        _on_sphere(points, radii=radii[:1])


def test_look_ahead_keeps_the_margin_from_where_the_body_will_be():
    """One point per group, so the soft-min is the distance itself: a sphere closing at speed v
    straight on a point adds τ v (d(x, z + τ ż) = d - τ v exactly); one moving away adds nothing."""
    tau = 0.2

    def points(s):  # group 0 at the state, group 1 0.5 m further along x
        x = torch.stack([s, s + torch.tensor([0.5, 0.0, 0.0], dtype=s.dtype)], dim=1)[:, :, None, :]
        return x, torch.eye(3, dtype=s.dtype).expand(*x.shape, 3)

    c = _on_sphere(points, look_ahead=tau)
    assert c.external_dim == 4  # [centre (2), its velocity (2)]
    s = torch.tensor([[0.4, 0.0, 0.0]], dtype=torch.float64)
    z = torch.tensor([[0.7, 0.0, -1.5, 0.0]], dtype=torch.float64)  # between the groups, moving to group 0
    still = _on_sphere(points)
    now = still(s, z[:, :2])
    torch.testing.assert_close(c(s, z), now + torch.tensor([[tau * 1.5, 0.0]], dtype=torch.float64))
    future = z[:, :2] + tau * z[:, 2:]
    torch.testing.assert_close(c(s, z)[:, 0], still(s, future)[:, 0])
    # dk/dż is exact: finite differences in the velocity part of z
    ev = c.evaluate(s, z, with_z=True)
    fd = fd_jacobian(lambda v: c(s, v), z)[..., 2:]
    torch.testing.assert_close(ev.jac_z[..., 2:], fd, atol=1e-7, rtol=1e-6)
    torch.testing.assert_close(ev.jac, still.evaluate(s, z[:, :2]).jac)
    with pytest.raises(RedsdfError, match="look_ahead must be a number >= 0"):
        _on_sphere(points, look_ahead=-1.0)


def test_an_articulated_field_is_refused_where_it_cannot_get_its_configuration():
    def points(s):
        return s[:, None, :]

    with pytest.raises(RedsdfError, match="give it a FieldConstraint of its own"):
        FieldConstraint([MovingSphere(), Sphere((0, 0, 0), 0.1)], points, 0.05, 1, 3)
    with pytest.raises(RedsdfError, match="leave external_dim at 0"):
        FieldConstraint(MovingSphere(), points, 0.05, 1, 3, external_dim=2)
    with pytest.raises(RedsdfError, match="look_ahead needs an articulated field"):
        FieldConstraint(Sphere((0, 0, 0), 0.1), points, 0.05, 1, 3, look_ahead=0.1)
    with pytest.raises(RedsdfError, match="margin must be a number >= 0"):
        FieldConstraint(Sphere((0, 0, 0), 0.1), points, float("nan"), 1, 3)


def test_far_value_is_exact_for_the_states_beyond_the_cutoff_and_flags_them():
    """A sphere's field is exact everywhere, so its far-field rows are its rows; the flag says which
    states have every point beyond the cutoff (those a screen may decide alone)."""
    points = lambda s: torch.stack([s, s + torch.tensor([0.3, 0.0, 0.0], dtype=s.dtype)], 1)  # noqa: E731
    c = FieldConstraint(Sphere((0.0, 0.0, 0.0), 0.1), points, 0.05, 2, 3)
    s = torch.tensor([[1.0, 0.0, 0.0], [0.05, 0.0, 0.2], [-0.5, 0.0, 0.0]], dtype=torch.float64)
    rows, exact = c.far_value(s, None, 0.2)
    torch.testing.assert_close(rows, c.screened_value(s, None, 0.2))
    assert exact.tolist() == [True, False, False]  # the third state's second point is 0.1 m from the sphere
    both = ConstraintSet({"a": c, "b": c})
    rows2, exact2 = both.far_value(s, None, 0.2)
    assert rows2.shape == (3, 4) and torch.equal(exact2, exact)


def _box_field():
    """A small learned field (box prior) in float64, and the box of its prior."""
    from redsdf.fields import NetworkConfig
    from redsdf.fields.primitives import Box
    from redsdf.fields.redsdf import ReDSDF

    torch.manual_seed(0)
    field = ReDSDF(centre=(0.0, 0.0, 0.0), bounding_radius=0.4, far_field="box", box_center=(0.0, 0.0, 0.0),
                   box_half_extents=(0.3, 0.2, 0.1), network=NetworkConfig(hidden=32, layers=2)).double()
    return field, Box((0.0, 0.0, 0.0), (0.3, 0.2, 0.1))


def _two_groups(s):
    """Group 0: three points at the state; group 1: the same 1 m further along x (B, 2, 3, 3)."""
    near = s[:, None, :] + torch.tensor([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.02, 0.0]], dtype=s.dtype)
    return torch.stack([near, near + torch.tensor([1.0, 0.0, 0.0], dtype=s.dtype)], 1)


def test_a_screened_field_constraint_is_exact_near_and_the_box_prior_beyond():
    """``screen_beyond``: rows and Jacobians of points within the cutoff are the learned field's,
    those beyond are the box prior's (its closed-form gradient), and the Jacobian matches finite
    differences away from the cutoff."""
    field, box = _box_field()
    kwargs = dict(margin=0.05, groups=2, state_dim=3, reduce="softmin", temperature=0.01)
    exact = FieldConstraint(field, _two_groups, **kwargs)
    screened = FieldConstraint(field, _two_groups, screen_beyond=0.2, **kwargs)
    prior = FieldConstraint(box, _two_groups, **kwargs)
    s = torch.tensor([[0.0, 0.0, 0.18], [0.35, 0.05, 0.0], [-0.1, 0.25, 0.05]], dtype=torch.float64)
    got, want, far = screened.evaluate(s), exact.evaluate(s), prior.evaluate(s)
    torch.testing.assert_close(got.k[:, 0], want.k[:, 0])  # group 0: every point within 0.2 m of the box
    torch.testing.assert_close(got.jac[:, 0], want.jac[:, 0])
    torch.testing.assert_close(got.k[:, 1], far.k[:, 1])  # group 1: 0.65 m and more from it
    torch.testing.assert_close(got.jac[:, 1], far.jac[:, 1])
    torch.testing.assert_close(screened.value(s), got.k)
    torch.testing.assert_close(got.jac, fd_jacobian(screened.value, s), atol=1e-6, rtol=1e-5)
    assert not torch.allclose(want.k[:, 1], far.k[:, 1], atol=1e-9)  # the prior differs from the untrained net


def test_screen_beyond_is_refused_for_articulated_fields_and_at_or_inside_the_margin():
    field, _ = _box_field()
    with pytest.raises(RedsdfError, match="above the margin"):
        FieldConstraint(field, _two_groups, 0.05, 2, 3, screen_beyond=0.05)
    with pytest.raises(RedsdfError, match="above the margin"):
        FieldConstraint(field, _two_groups, 0.05, 2, 3, screen_beyond=float("nan"))
    with pytest.raises(RedsdfError, match="rigid fields"):
        FieldConstraint(MovingSphere(), lambda s: s[:, None, :], 0.05, 1, 3, screen_beyond=0.2)
