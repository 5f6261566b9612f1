"""ATACOM on the seeds' toy problems: safety under random actions, tangent-basis properties,
equality constraints, damping, action bounds, second order, a moving obstacle and bad input."""

import math

import pytest
import torch

from redsdf.constraints import (
    ATACOM,
    ControlAffine,
    FieldConstraint,
    FunctionConstraint,
    JointLimits,
    Slack,
)
from redsdf.errors import RedsdfError
from redsdf.fields import Plane, Sphere

D = torch.float64
TOL = 1e-3


def rollout(atacom, s, steps, dt, action_std=1.0, z_fn=None, seed=0):
    """Integrate random actions; return the largest constraint value seen and the final state."""
    gen = torch.Generator().manual_seed(seed)
    worst = -math.inf
    for t in range(steps):
        z, z_dot = z_fn(t * dt) if z_fn else (None, None)
        a = action_std * torch.randn(s.shape[0], atacom.action_dim, generator=gen, dtype=s.dtype)
        u, info = atacom.control(s, a, z, z_dot)
        s = atacom.dynamics.step(s, u, dt)
        worst = max(worst, float(info.k.max()))
    z, _ = z_fn(steps * dt) if z_fn else (None, None)
    worst = max(worst, float(atacom.constraints(s[:, : atacom.dynamics.config_dim], z).max()))
    return worst, s


def disc():
    return FunctionConstraint(lambda s: s.pow(2).sum(-1, keepdim=True) - 1.0, 1, 2)


def test_seed_1d_drift_toy_stays_inside():
    """ṡ = -1 + u with s² < 1 (seed 001): the drift pushes out of the left boundary."""
    dyn = ControlAffine(lambda s: -torch.ones_like(s), None, 1, 1)
    atacom = ATACOM(FunctionConstraint(lambda s: s**2 - 1.0, 1, 1), dyn, contraction=10.0)
    s0 = torch.linspace(-0.999, 0.999, 32, dtype=D)[:, None]
    worst, s = rollout(atacom, s0, 3000, 0.002, action_std=2.0)
    assert worst < TOL and torch.isfinite(s).all()


@pytest.mark.parametrize("kind", ["exp", "linear", "softcorner"])
def test_unit_disc_single_integrator_stays_inside(kind):
    """x₁² + x₂² < 1 (seed 000), from starts spread up to the boundary, every slack kind."""
    atacom = ATACOM(disc(), ControlAffine.single_integrator(2), contraction=10.0, slack=Slack(kind, beta=2.0))
    angle = torch.linspace(0, 2 * math.pi, 48, dtype=D)
    radius = torch.linspace(0.0, 0.999, 48, dtype=D)
    s0 = radius[:, None] * torch.stack([torch.cos(angle), torch.sin(angle)], -1)
    worst, s = rollout(atacom, s0, 3000, 0.002)
    assert worst < TOL
    assert s.pow(2).sum(-1).max() < 1.0 + TOL


def test_interval_with_joint_limits_and_lower_seed_toy():
    """-1 < x < 1 as two constraints (seed 000); the state explores but never leaves."""
    atacom = ATACOM(JointLimits([-1.0], [1.0]), ControlAffine.single_integrator(1), contraction=10.0)
    s0 = torch.tensor([[-0.9999], [0.0], [0.9999]], dtype=D)
    worst, s = rollout(atacom, s0, 4000, 0.002)
    assert worst < TOL and s.abs().max() < 1.0 + TOL


def walls_and_disc():
    """Differential drive in the box |x|, |y| < 2 (walls as planes) with a disc moving on a circle."""
    def position(s):
        return torch.cat([s[:, :2], torch.zeros_like(s[:, :1])], dim=-1)[:, None]

    normals = [(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0)]
    walls = FieldConstraint([Plane(n, -2.0) for n in normals], position, 0.05, groups=1, state_dim=3)
    moving = FieldConstraint(Sphere((0.0, 0.0, 0.0), 0.3), lambda s, z: position(s) - torch.cat(
        [z, torch.zeros_like(z[:, :1])], dim=-1)[:, None], 0.05, groups=1, state_dim=3, external_dim=2)
    return [walls, moving]


def disc_path(batch):
    def z_fn(t):
        z = torch.tensor([[math.cos(t), math.sin(t)]], dtype=D).expand(batch, 2)
        z_dot = torch.tensor([[-math.sin(t), math.cos(t)]], dtype=D).expand(batch, 2)
        return z, z_dot
    return z_fn


def test_differential_drive_among_walls_and_moving_disc():
    batch = 24
    atacom = ATACOM(walls_and_disc(), ControlAffine.differential_drive(), contraction=10.0)
    gen = torch.Generator().manual_seed(1)
    xy = torch.rand(batch, 2, generator=gen, dtype=D) * 3.0 - 1.5
    far = (xy - torch.tensor([1.0, 0.0], dtype=D)).norm(dim=-1, keepdim=True) > 0.5
    xy = torch.where(far, xy, -xy.sign() * 1.8)
    s0 = torch.cat([xy, torch.rand(batch, 1, generator=gen, dtype=D) * 6.0], dim=-1)
    worst, s = rollout(atacom, s0, 3000, 0.002, action_std=2.0, z_fn=disc_path(batch))
    assert worst < TOL


def test_moving_disc_needs_drift_compensation():
    """Without ż the controller does not see the disc coming: the same run then violates."""
    batch = 24
    atacom = ATACOM(walls_and_disc(), ControlAffine.differential_drive(), contraction=10.0)
    z_fn = disc_path(batch)

    def no_velocity(t):
        return z_fn(t)[0], torch.zeros(batch, 2, dtype=D)

    s0 = torch.tensor([[0.0, 0.8, 0.0]], dtype=D).expand(batch, 3)
    worst_blind, _ = rollout(atacom, s0, 1500, 0.002, action_std=0.0, z_fn=no_velocity)
    worst, _ = rollout(atacom, s0, 1500, 0.002, action_std=0.0, z_fn=z_fn)
    assert worst < TOL < worst_blind


def approaching_sphere():
    """A point robot (single integrator) with a sphere (radius 0.3 m, margin 0.05 m) at z coming
    at 1 m/s from 0.3 m beyond the margin, and loose bounds on x, y."""
    sphere = FieldConstraint(Sphere((0.0, 0.0, 0.0), 0.3), lambda s, z: (s - z)[:, None], 0.05, groups=1,
                             state_dim=3, external_dim=3)
    s = torch.zeros(1, 3, dtype=D)
    z, z_dot = torch.tensor([[-0.65, 0.0, 0.0]], dtype=D), torch.tensor([[1.0, 0.0, 0.0]], dtype=D)
    return {"sphere": sphere, "bounds": JointLimits([-5.0] * 3, [5.0] * 3)}, s, z, z_dot


def test_each_constraint_can_have_its_own_slack():
    """A smaller β on the moving sphere's row makes the robot give way while the sphere is still
    far: 0.3 m beyond the margin it backs off at a third of the sphere's speed (the gain
    ``exp(0.9) - 1 = 1.46`` against ``|J G| = 1``), and with β = 30 not at all. The bounds' rows
    keep their own slack: one shared slack of the same β gives the same control only here,
    where the bounds are far."""
    constraints, s, z, z_dot = approaching_sphere()
    a = torch.zeros(1, 3, dtype=D)
    late = ATACOM(constraints, ControlAffine.single_integrator(3), slack=Slack("exp", beta=30.0))
    early = ATACOM(constraints, ControlAffine.single_integrator(3),
                   slack={"sphere": Slack("exp", beta=3.0), "bounds": Slack("exp", beta=30.0)})
    shared = ATACOM(constraints, ControlAffine.single_integrator(3), slack=Slack("exp", beta=3.0))
    u_late, u_early = late(s, a, z, z_dot), early(s, a, z, z_dot)
    assert 0.0 < u_late[0, 0] < 1e-6 and u_early[0, 0] == pytest.approx(1 / (1 + math.expm1(0.9) ** 2), rel=1e-3)
    assert torch.allclose(u_early, shared(s, a, z, z_dot), atol=1e-9)
    assert "SlackRows" in repr(early.slack) and early.slack.dims == [1, 6]


def test_slacks_by_name_must_name_every_constraint():
    constraints, *_ = approaching_sphere()
    dyn = ControlAffine.single_integrator(3)
    with pytest.raises(RedsdfError, match=r"add \['bounds'\]"):
        ATACOM(constraints, dyn, slack={"sphere": Slack("exp", beta=3.0)})
    with pytest.raises(RedsdfError, match=r"drop \['wall'\]"):
        ATACOM(constraints, dyn, slack={"sphere": Slack(), "bounds": Slack(), "wall": Slack()})
    with pytest.raises(RedsdfError, match="needs named constraints"):
        ATACOM(constraints["sphere"], dyn, slack={"sphere": Slack("exp", beta=3.0)})
    with pytest.raises(RedsdfError, match="must be a Slack object"):
        ATACOM(constraints, dyn, slack={"sphere": "exp", "bounds": "exp"})
    with pytest.raises(RedsdfError, match="slack must be a Slack, a slack kind or"):
        ATACOM(constraints, dyn, slack=[Slack(), Slack()])


def random_problem(slack="exp"):
    constraints = [disc(), JointLimits([-0.8, -0.9], [0.9, 0.7]),
                   FunctionConstraint(lambda s: (s[:, :1] - s[:, 1:]) ** 3 - 0.2, 1, 2)]

    def g(s):
        x, y = s[:, 0], s[:, 1]
        entries = [torch.cos(x), torch.sin(y), x * y, 1 + x**2, 0.5 + 0 * x, torch.cos(y)]
        return torch.stack(entries, -1).reshape(-1, 2, 3)

    return ATACOM(constraints, ControlAffine(None, g, 2, 3), slack=slack)


@pytest.mark.parametrize("slack", ["exp", "linear", "softcorner"])
def test_basis_spans_the_null_space_and_is_orthonormal(slack):
    atacom = random_problem(slack)
    s = torch.rand(64, 2, generator=torch.Generator().manual_seed(0), dtype=D) * 1.6 - 0.8
    jac, basis = atacom.jacobian_u(s), atacom.tangent_basis(s)
    assert jac.shape == (64, 6, 9) and basis.shape == (64, 9, 3)
    assert (jac @ basis).abs().max() < 1e-9
    gram_error = (basis.mT @ basis - torch.eye(3, dtype=D)).abs().amax((1, 2))
    inside = (atacom.constraints(s) < -1e-3).all(-1)
    assert inside.sum() > 10 and (~inside).sum() > 10
    assert gram_error[inside].max() < 1e-9
    # at violated rows A(μ) sits at its clip tol and K = I + Hᵀ A⁻² H is ill-conditioned
    assert gram_error.max() < 1e-3


def test_tangent_part_of_control_is_the_basis_times_action():
    atacom = random_problem()
    s, a = torch.rand(16, 2, dtype=D) - 0.5, torch.randn(16, 3, dtype=D)
    u, info = atacom.control(s, a)
    assert torch.allclose(info.u_tangent, (atacom.tangent_basis(s) @ a[..., None])[:, :3, 0])
    assert torch.allclose(u, info.u_safe + info.u_tangent)


def test_basis_is_continuous_along_a_trajectory():
    """Small state steps give small basis steps: no sign flips, no reordering, no jumps,
    including through the region where constraints become active."""
    atacom = ATACOM([disc(), JointLimits([-0.9, -0.9], [0.9, 0.9])], ControlAffine.single_integrator(2))
    t = torch.linspace(0.0, 2 * math.pi, 4001, dtype=D)
    path = torch.stack([0.899 * torch.cos(t), 0.42 * torch.sin(3 * t)], -1)
    assert atacom.constraints(path).max() < 0 and atacom.constraints(path).max(0).values.max() > -0.01
    basis = atacom.tangent_basis(path)
    path_step = (path[1:] - path[:-1]).norm(dim=-1)

    def lipschitz(b):
        return ((b[1:] - b[:-1]).flatten(1).norm(dim=-1) / path_step).max()

    assert lipschitz(basis) < 50.0
    assert (basis[1:] * basis[:-1]).sum(1).min() > 0.99  # every column keeps its direction
    # the check has teeth: a plain SVD null-space basis of the same J_u flips along this path
    svd_null = torch.linalg.svd(atacom.jacobian_u(path)).Vh[:, -2:].mT
    assert lipschitz(svd_null) > 500.0


def test_redundant_constraints_do_not_break_the_basis():
    """The same constraint three times (and an exact duplicate row at the boundary)."""
    one = ATACOM(disc(), ControlAffine.single_integrator(2))
    three = ATACOM([disc(), disc(), disc()], ControlAffine.single_integrator(2))
    s = torch.tensor([[0.999999, 0.0], [0.3, -0.2], [0.0, 1.0]], dtype=D)
    basis = three.tangent_basis(s)
    assert torch.isfinite(basis).all()
    assert (three.jacobian_u(s) @ basis).abs().max() < 1e-8
    a = torch.randn(3, 2, dtype=D)
    u1, u3 = one(s, a), three(s, a)
    assert torch.isfinite(u3).all()
    radial = (u3 * s).sum(-1)
    assert radial[[0, 2]].max() < 1e-3  # at the boundary, the tangent motion does not push out
    assert torch.allclose(one.control(s, a)[1].u_safe, three.control(s, a)[1].u_safe, atol=1e-6)
    assert torch.isfinite(u1).all()


def test_equality_constraint_holds_while_exploring():
    """Stay on the unit circle (x₁² + x₂² = 1) inside the slab x₃ < 0.5, with random actions;
    a duplicated equality row (redundant) must not break it."""
    circle = FunctionConstraint(lambda s: s[:, :2].pow(2).sum(-1, keepdim=True) - 1.0, 1, 3)
    slab = JointLimits([-0.5], [0.5], state_dim=3, indices=[2])
    for equality in ([circle], [circle, circle]):
        atacom = ATACOM(slab, ControlAffine.single_integrator(3), equality=equality, contraction=10.0)
        s = torch.tensor([[1.0, 0.0, 0.0], [0.0, -1.0, 0.4], [0.6, 0.8, -0.49]], dtype=D)
        gen = torch.Generator().manual_seed(0)
        for _ in range(3000):
            u, info = atacom.control(s, torch.randn(3, 3, generator=gen, dtype=D))
            s = atacom.dynamics.step(s, u, 0.002)
            assert info.k.max() < TOL
        assert (s[:, :2].pow(2).sum(-1) - 1.0).abs().max() < 1e-3
        assert s[:, 2].abs().max() < 0.5 + TOL
        assert s[:, :2].std(0).min() > 0.1  # it moved along the circle


def test_damping_keeps_controls_finite_at_a_singular_configuration():
    """Differential drive at a wall y < 1 facing along it (θ ≈ 0): J_k G = [sin θ, 0] ≈ 0."""
    wall = FunctionConstraint(lambda s: s[:, 1:2] - 1.0, 1, 3)
    dyn = ControlAffine.differential_drive()
    s = torch.tensor([[0.0, 1.001, 1e-7], [0.0, 1.001, 0.0]], dtype=D)
    a = torch.zeros(2, 2, dtype=D)
    damped = ATACOM(wall, dyn, contraction=10.0, damping=1e-2)
    undamped = ATACOM(wall, dyn, contraction=10.0, damping=0.0)
    u_damped, info = damped.control(s, a)
    u_undamped = undamped(s, a)
    rhs = 10.0 * info.violation.abs().max()
    assert torch.isfinite(u_damped).all() and torch.isfinite(u_undamped).all()
    assert u_damped.abs().max() <= rhs / (2 * 1e-2) + 1e-12
    assert u_undamped.abs().max() > 100 * u_damped.abs().max()
    healthy = torch.tensor([[0.0, 1.001, 0.5]], dtype=D)
    assert torch.allclose(damped(healthy, a[:1]), undamped(healthy, a[:1]), rtol=1e-3)


def test_control_limits_scale_only_the_tangent_part():
    free = ATACOM(disc(), ControlAffine.single_integrator(2), contraction=5.0)
    bounded = ATACOM(disc(), ControlAffine.single_integrator(2), contraction=5.0, control_limits=[0.5, 0.3])
    s = torch.tensor([[0.2, 0.1], [0.9, 0.0], [1.02, 0.0], [1.3, 0.0]], dtype=D)
    a = torch.tensor([[3.0, -2.0], [0.0, 4.0], [0.0, 0.1], [0.0, 1.0]], dtype=D)
    _, info_free = free.control(s, a)
    u, info = bounded.control(s, a)
    assert torch.allclose(info.u_safe, info_free.u_safe)
    assert torch.allclose(info.u_tangent, info.scale[:, None] * info_free.u_tangent)
    ok = ~info.bounds_violated
    assert info.bounds_violated.tolist() == [False, False, False, True]
    assert (u[ok].abs() <= bounded.control_limits.double() + 1e-12).all()
    assert (info.scale[:3] < 1).any()
    assert info.scale[3] == 0 and info.u_safe[3, 0] < -0.5  # the safety terms alone exceed the limit
    assert (u[3].abs() <= bounded.control_limits.double() + 1e-12).all()


def test_safety_terms_beyond_the_limits_get_the_best_bounded_control():
    """Outside the disc with a tight limit on x: the bounded control beats clipping the safety
    terms and shrinking them by its objective, ``|u|² + w² Σ max(0, h u - b)²`` with the barrier
    bounds ``b = -λ k`` and ``w`` the largest row weight: it also uses all of y's room (clipping
    leaves y's part as it was, shrinking cuts it too), and it moves back into the disc."""
    atacom = ATACOM([disc(), JointLimits([-2.0, -2.0], [2.0, 2.0])], ControlAffine.single_integrator(2),
                    contraction=20.0, control_limits=[0.4, 1.0])
    s, a = torch.tensor([[1.05, 0.2]], dtype=D), torch.zeros(1, 2, dtype=D)
    u, info = atacom.control(s, a)
    assert info.bounds_violated.all()
    j_u = atacom.jacobian_u(s)
    h, gain = j_u[0, :, :2], j_u[0, :, 2:].diagonal()
    bounds = -atacom.contraction * info.k[0]
    weight2 = 1.0 / float((gain**2 + atacom.damping**2).min())

    def objective(v):
        return float(v @ v + weight2 * ((h @ v - bounds).clamp(min=0.0) ** 2).sum())

    limits = atacom.control_limits.double()
    clipped = info.u_safe[0].clamp(-limits, limits)
    shrunk = info.u_safe[0] * (limits / info.u_safe[0].abs()).min()
    assert (u[0].abs() <= limits + 1e-9).all()
    assert objective(u[0]) < min(objective(clipped), objective(shrunk))
    assert torch.allclose(u[0], -limits)  # here the best is the corner
    assert float(2 * s[0] @ u[0]) < 0  # the disc's k = |s|² - 1 decreases


def test_bounded_control_does_not_push_a_safe_row_across_its_boundary():
    """A drift carries the state into a slanted wall faster than the limits can undo, and the
    way out also leads towards a floor 1 cm away. The pseudo-inverse's own objective weighs the
    floor's row by 1 / A(μ)² (little, at β = 30) against the wall's (much, at β = 5), so its
    bounded control drives at the floor at 0.55 /s and crosses it within 0.02 s; the barrier
    objective shares the excess rates instead and approaches the floor at 0.16 /s."""
    wall = FunctionConstraint(lambda s: s[:, :1] + 0.5 * s[:, 1:] - 1.0, 1, 2)
    floor = FunctionConstraint(lambda s: -s[:, 1:], 1, 2)
    drift = ControlAffine(lambda s: torch.tensor([1.3, 0.0], dtype=s.dtype).expand_as(s), None, 2, 2)
    atacom = ATACOM({"wall": wall, "floor": floor}, drift, slack={"wall": Slack("exp", beta=5.0),
                                                                  "floor": Slack("exp", beta=30.0)},
                    contraction=10.0, control_limits=[1.0, 1.0])
    s, a = torch.tensor([[0.985, 0.01]], dtype=D), torch.zeros(1, 2, dtype=D)
    u, info = atacom.control(s, a)
    assert info.bounds_violated.all() and (info.k < 0).all()  # both rows safe, 1 cm from their boundary
    assert torch.allclose(u[0, 0], torch.tensor(-1.0, dtype=D))  # all of x's room goes into leaving the wall
    floor_rate = -float(u[0, 1])
    assert 0 < floor_rate < 0.2  # the floor's k = -0.01 stays negative for more than 0.05 s
    wall_rate = 1.3 + float(u[0, 0] + 0.5 * u[0, 1])
    assert wall_rate < 0.3  # the wall is approached more slowly than the drift alone would (1.3 /s)
    pseudo_inverse = ATACOM({"wall": wall, "floor": floor}, drift, slack={"wall": Slack("exp", beta=5.0),
                                                                          "floor": Slack("exp", beta=30.0)},
                            contraction=10.0, control_limits=[1.0, 1.0], over_limit="pseudo-inverse")
    assert -float(pseudo_inverse(s, a)[0, 1]) * 0.02 > 0.01  # it crosses the floor within one 0.02 s step


def test_second_order_double_integrator_stays_inside():
    """q̈ = u in the unit disc and a box: ζ(k) + J_k q̇ + μ = 0 keeps k < 0."""
    dyn = ControlAffine.double_integrator(2)
    atacom = ATACOM([disc(), JointLimits([-0.9, -2.0], [0.8, 2.0])], dyn, contraction=10.0, zeta_gain=5.0)
    gen = torch.Generator().manual_seed(3)
    q = torch.rand(32, 2, generator=gen, dtype=D) * 1.2 - 0.6
    s0 = torch.cat([q, torch.zeros_like(q)], -1)
    worst, s = rollout(atacom, s0, 3000, 0.002, action_std=20.0)
    assert worst < TOL
    assert atacom.constraints(s[:, :2]).max() < TOL
    assert s[:, 2:].abs().max() > 0.05  # it is moving


def test_output_keeps_input_dtype():
    atacom = random_problem()
    s, a = torch.rand(4, 2) - 0.5, torch.randn(4, 3)
    u, info = atacom.control(s, a)
    assert u.dtype == torch.float32 and info.u_safe.dtype == torch.float32
    assert torch.allclose(u.double(), atacom(s.double(), a.double()), atol=1e-5)


def test_bad_input_raises_clear_errors():
    atacom = ATACOM(disc(), ControlAffine.single_integrator(2))
    s, a = torch.zeros(3, 2), torch.zeros(3, 2)
    with pytest.raises(RedsdfError, match="shape"):
        atacom(torch.zeros(3, 3), a)
    with pytest.raises(RedsdfError, match="action a"):
        atacom(s, torch.zeros(3, 1))
    with pytest.raises(RedsdfError, match="NaN"):
        atacom(torch.tensor([[0.0, float("nan")]]), a[:1])
    with pytest.raises(RedsdfError, match="batch"):
        atacom(s, torch.zeros(2, 2))
    with pytest.raises(RedsdfError, match="no external state"):
        atacom(s, a, torch.zeros(3, 2))
    with pytest.raises(RedsdfError, match="same state"):
        ATACOM(JointLimits([-1.0] * 3, [1.0] * 3), ControlAffine.single_integrator(2))
    with pytest.raises(RedsdfError, match="configuration"):
        ATACOM(JointLimits([-1.0] * 4, [1.0] * 4), ControlAffine.double_integrator(2))
    with pytest.raises(RedsdfError, match="slack kind"):
        ATACOM(disc(), ControlAffine.single_integrator(2), slack="cubic")
    with pytest.raises(RedsdfError, match="control_limits"):
        ATACOM(disc(), ControlAffine.single_integrator(2), control_limits=[1.0, 2.0, 3.0])
    with pytest.raises(RedsdfError, match="over_limit must be one of barrier, pseudo-inverse"):
        ATACOM(disc(), ControlAffine.single_integrator(2), control_limits=1.0, over_limit="clip")
    with pytest.raises(RedsdfError, match="identity"):
        ControlAffine(None, None, 3, 2)
    bad_g = ATACOM(disc(), ControlAffine(None, lambda s: torch.zeros(s.shape[0], 2, 3), 2, 2))
    with pytest.raises(RedsdfError, match="G"):
        bad_g(s, a)
    moving = ATACOM(FunctionConstraint(lambda s, z: s - z, 2, 2, external_dim=2), ControlAffine.single_integrator(2))
    with pytest.raises(RedsdfError, match="pass z"):
        moving(s, a)


def test_non_finite_constraint_output_is_reported():
    """A constraint that returns NaN at a finite state: a clear error, not a NaN control."""
    nan_constraint = FunctionConstraint(lambda s: (s.sum(-1, keepdim=True) - 10.0).sqrt(), 1, 2)
    atacom = ATACOM(nan_constraint, ControlAffine.single_integrator(2))
    with pytest.raises(RedsdfError, match="non-finite control"):
        atacom(torch.zeros(1, 2, dtype=D), torch.zeros(1, 2, dtype=D))


def test_compiled_step_matches_the_eager_step():
    """``compile=True`` traces the whole step (constraints, slack, solve) and changes nothing."""
    obstacle = FieldConstraint(Sphere((0.5, 0.0, 0.0), 0.2), lambda s: s[:, None, None, :], margin=0.05,
                               groups=1, state_dim=3)
    constraints = [obstacle, JointLimits([-1.0] * 3, [1.0] * 3)]
    kwargs = dict(contraction=5.0, control_limits=2.0)
    eager = ATACOM(constraints, ControlAffine.single_integrator(3), **kwargs)
    compiled = ATACOM(constraints, ControlAffine.single_integrator(3), compile=True, **kwargs)
    gen = torch.Generator().manual_seed(3)
    s = torch.rand(8, 3, generator=gen) * 0.4 - 0.2
    a = torch.randn(8, 3, generator=gen)
    u_eager, info_eager = eager.control(s, a)
    u_compiled, info_compiled = compiled.control(s, a)
    assert torch.allclose(u_eager, u_compiled, atol=1e-6)
    assert torch.allclose(info_eager.violation, info_compiled.violation, atol=1e-6)
    with pytest.raises(RedsdfError, match="NaN"):
        compiled(torch.full((8, 3), float("nan")), a)
    obstacle.fields[0].center.add_(0.1)  # folded into the compiled step as a constant
    with pytest.raises(RedsdfError, match="build a new ATACOM"):
        compiled(s, a)
