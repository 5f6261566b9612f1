"""Kinematic (link-frame) ReDSDF fields of a robot: the link prior, poses, gradients, files."""

import numpy as np
import pytest
import torch

from redsdf import RedsdfError, load_field, save_field
from redsdf.data.articulated import PosedRobot, union_signed_distance
from redsdf.fields import NativePrecision, NetworkConfig
from redsdf.fields.kinematic import KinematicReDSDF, LinkFrames, link_priors
from redsdf.fields.linkwise import LinkwiseLinear
from redsdf.fields.redsdf import ReDSDF
from tests.helpers import fd_jacobian


@pytest.fixture(scope="module")
def panda():
    from redsdf.kinematics import load_robot
    return load_robot("panda_arm")


@pytest.fixture(scope="module")
def field(panda):
    torch.manual_seed(0)
    field = KinematicReDSDF([0.0, 0.0, 0.5], 1.0, panda.num_joints, {"robot": "panda_arm", **link_priors(panda)},
                            network=NetworkConfig(link_hidden=32, link_layers=2))
    torch.nn.init.normal_(field.distance_head[-1].weight, std=0.3)  # as if trained: not the bare box prior
    return field


def test_link_prior_is_a_lower_bound_of_the_exact_distance_inside_and_out(panda, field):
    posed = PosedRobot.of(panda)
    rng = np.random.default_rng(0)
    for q in panda.sample_configurations(3, generator=torch.Generator().manual_seed(1), dtype=torch.float64):
        x = rng.uniform(-1.2, 1.2, (3000, 3)) + [0.0, 0.0, 0.5]
        exact, _ = union_signed_distance(posed.links, posed.poses(panda, q), x)
        prior = field.components(torch.tensor(x, dtype=torch.float32), q.float())["g"].detach().numpy()
        assert (prior <= exact + 1e-6).all()  # the pads (0.1 mm) keep float32 on the safe side
        near = exact < 0.05  # the hull planes hug the Panda's convex links: within 2 mm
        assert np.median(exact[near] - prior[near]) < 0.002


def test_precomputed_poses_give_the_same_field(panda, field):
    q = panda.sample_configurations(4, generator=torch.Generator().manual_seed(2))
    x = torch.rand(4, 50, 3) - 0.5
    by_q = field(x, q[:, None, :])
    by_poses = field.components(x, poses=field.link_poses(q)[:, None])["d"]
    assert by_q.shape == (4, 50)
    assert torch.allclose(by_q, by_poses, atol=1e-6)


def test_gradient_matches_finite_differences(panda, field):
    q = panda.sample_configurations(1, generator=torch.Generator().manual_seed(3))[0]
    field64 = KinematicReDSDF(**field.config).double()
    field64.load_state_dict(field.state_dict())
    x = torch.tensor([[0.3, 0.1, 0.6], [-0.2, 0.4, 0.2], [2.0, -1.0, 1.5]], dtype=torch.float64)
    _, grad = field64.distance_and_gradient(x, q.double())
    assert torch.allclose(grad, fd_jacobian(lambda v: field64(v, q.double()), x), atol=1e-6)


def test_kinematic_field_round_trips_through_a_file(tmp_path, panda, field):
    path = tmp_path / "panda.pt"
    save_field(field, path, {"object": "panda_arm"})
    loaded = load_field(path)
    q = panda.sample_configurations(2, generator=torch.Generator().manual_seed(4))
    x = torch.rand(2, 10, 3)
    assert torch.equal(field(x, q[:, None]), loaded(x, q[:, None]))


def test_unknown_links_or_robot_are_clear_errors(panda):
    boxes = link_priors(panda)
    wrong = LinkFrames("panda_arm", ["no_such_link"] + boxes["links"][1:], boxes["box_centers"],
                       boxes["box_half_extents"], boxes["box_rotations"])
    with pytest.raises(RedsdfError, match="no links"):
        wrong.poses(torch.zeros(1, 7))
    with pytest.raises(RedsdfError, match="neither a named model"):
        LinkFrames("not_a_robot", **boxes).poses(torch.zeros(1, 7))
    with pytest.raises(RedsdfError, match="prior of a kinematic field: build a KinematicReDSDF"):
        ReDSDF([0.0, 0.0, 0.0], 1.0, far_field="links")
    with pytest.raises(RedsdfError, match="a kinematic field takes none"):
        KinematicReDSDF([0.0, 0.0, 0.0], 1.0, 7, {"robot": "panda_arm", **link_priors(panda)},
                        encoding={"grid_levels": 2})


def test_linkwise_layer_is_one_affine_map_per_link():
    torch.manual_seed(5)
    layer = LinkwiseLinear(3, 4, 2)
    x = torch.randn(3, 10, 4)
    expected = torch.stack([x[k] @ layer.weight[k] + layer.bias[k] for k in range(3)])
    assert torch.allclose(layer(x), expected, atol=1e-6)


def test_a_link_only_changes_the_field_where_it_is_nearest(panda, field):
    """The field is the minimum over per-link fields: turning the last joint moves link 7, the
    hand and the fingers only, so wherever another link is nearest in both poses, d is unchanged."""
    q = panda.sample_configurations(1, generator=torch.Generator().manual_seed(6))[0]
    turned = q.clone()
    turned[6] += 0.8
    x = (torch.rand(500, 3, generator=torch.Generator().manual_seed(7)) * torch.tensor([0.6, 0.6, 0.4])
         - torch.tensor([0.3, 0.3, 0.0]))
    before, after = field.components(x, q), field.components(x, turned)
    moving = [field.links.links.index(n)
              for n in ("panda_link7", "panda_hand", "panda_leftfinger", "panda_rightfinger")]
    static = ~torch.isin(before["link"], torch.tensor(moving)) & ~torch.isin(after["link"], torch.tensor(moving))
    assert static.sum() > 100
    assert torch.equal(before["d"][static], after["d"][static])


def test_native_precision_runs_a_float32_field_for_float64_callers(panda, field):
    """A float32 articulated field answers float64 queries in float64, with its float32 values and
    gradients (x and q) flowing back through the casts."""
    wrapped = NativePrecision(field.float())
    assert wrapped.q_dim == field.q_dim and wrapped.compute_dtype == torch.float32
    gen = torch.Generator().manual_seed(0)
    x = (torch.rand(64, 3, generator=gen, dtype=torch.float64) - 0.5) * 1.2 + torch.tensor([0.0, 0.0, 0.5])
    q = panda.home.double().expand(64, -1).clone().requires_grad_(True)
    d, grad = wrapped.distance_and_gradient(x, q)
    assert d.dtype == grad.dtype == torch.float64
    d32, grad32 = field.distance_and_gradient(x.float(), q.float())
    torch.testing.assert_close(d, d32.double())
    torch.testing.assert_close(grad, grad32.double())
    with torch.enable_grad():
        (dq,) = torch.autograd.grad(wrapped(x, q).sum(), q)
    assert dq.dtype == torch.float64 and dq.abs().max() > 0


def test_screened_distance_is_exact_where_a_link_box_is_near(panda, field):
    generator = torch.Generator().manual_seed(2)
    q = panda.sample_configurations(4, generator=generator)
    x = torch.rand(4, 500, 3, generator=generator) * 1.6 - torch.tensor([0.8, 0.8, 0.3])
    config = q[:, None, :]  # one configuration per batch row, shared by its points
    with torch.no_grad():
        parts, screened = field.components(x, config), field.screened_distance(x, config, cutoff=0.2)
    near = parts["g"] <= 0.2
    assert 0.05 < near.float().mean() < 0.95  # both sides of the cutoff are tested
    torch.testing.assert_close(screened[near], parts["d"][near], atol=1e-6, rtol=0)
    # beyond the cutoff: a lower bound of g that stays beyond it (g, or the distance to the links' balls)
    assert (screened[~near] > 0.2).all() and (screened[~near] <= parts["g"][~near] + 1e-6).all()
    # repeated configurations: their poses computed once, or, with q's gradient, each row on its own
    repeated = config.repeat_interleave(2, dim=0)
    twice = x.repeat_interleave(2, dim=0)
    with torch.no_grad():
        torch.testing.assert_close(field.screened_distance(twice, repeated, 0.2), screened.repeat_interleave(2, 0))
    repeated.requires_grad_(True)
    with torch.enable_grad():
        rows = near.repeat_interleave(2, 0)
        (screened_grad,) = torch.autograd.grad(field.screened_distance(twice, repeated, 0.2)[rows].sum(), repeated)
        (exact_grad,) = torch.autograd.grad(field.distance(twice, repeated)[rows].sum(), repeated)
    assert exact_grad.abs().max() > 0
    torch.testing.assert_close(screened_grad, exact_grad, atol=1e-3, rtol=1e-3)  # float32 sums of many points


def test_the_far_bound_is_the_distance_to_the_link_balls_and_the_screened_distance_beyond_them(panda, field):
    q = panda.sample_configurations(4, generator=torch.Generator().manual_seed(4))
    x = torch.rand(4, 500, 3) * 1.6 - torch.tensor([0.8, 0.8, 0.3])
    config = q[:, None, :]
    with torch.no_grad():
        bound, screened = field.far_bound(x, config), field.screened_distance(x, config, cutoff=0.2)
        balls = field.links.ball_distances(x, field.link_poses(q)[:, None]).amin(-1)
    torch.testing.assert_close(bound, balls, atol=1e-6, rtol=0)
    beyond = bound > 0.2
    assert 0.05 < beyond.float().mean() < 0.95
    assert torch.equal(bound[beyond], screened[beyond])


def test_the_link_balls_bound_the_link_priors_from_below(panda, field):
    frames = field.links
    poses = field.link_poses(panda.sample_configurations(3, generator=torch.Generator().manual_seed(3)))
    x = torch.rand(3, 400, 3) * 2 - 1
    balls = frames.ball_distances(x, poses[:, None])
    priors = frames.prior_distances(LinkFrames.local(x, poses[:, None]) - frames.box_centers)
    assert balls.shape == priors.shape == (3, 400, len(frames.links))
    assert (balls <= priors + 1e-6).all()
    # at each box's centre the ball's distance is minus its radius
    centres = torch.einsum("bnji,bnj->bni", poses[..., :3], frames.box_centers - poses[..., 3])
    torch.testing.assert_close(torch.diagonal(frames.ball_distances(centres, poses[:, None]), dim1=-2, dim2=-1),
                               -frames.link_radii.expand(3, -1), atol=1e-5, rtol=0)
