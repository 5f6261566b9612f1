import pytest
import torch

from redsdf import RedsdfError
from redsdf.fields import EncodingConfig, NetworkConfig
from redsdf.fields.io import load_field, save_field
from redsdf.fields.primitives import Box
from redsdf.fields.redsdf import ReDSDF
from tests.helpers import fd_jacobian

BOX = dict(box_center=(0.5, -1.0, 0.2), box_half_extents=(0.3, 0.2, 0.1))


def make_field(far_field="box", **kw):
    torch.manual_seed(0)
    return ReDSDF(centre=(0.5, -1.0, 0.2), bounding_radius=0.4, far_field=far_field,
                  network=NetworkConfig(hidden=32, layers=2), **BOX, **kw)


def test_gradient_matches_finite_differences_float64():
    field = make_field().double()
    x = torch.randn(64, 3, dtype=torch.float64) * 0.5 + torch.tensor([0.5, -1.0, 0.2], dtype=torch.float64)
    _, grad = field.distance_and_gradient(x)
    torch.testing.assert_close(grad, fd_jacobian(field, x), atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("far_field", ["box", "sphere", "point"])
def test_far_away_the_field_tends_to_its_prior(far_field):
    field = make_field(far_field)
    direction = torch.nn.functional.normalize(torch.randn(500, 3), dim=-1)
    x = torch.tensor([0.5, -1.0, 0.2]) + direction * 50.0
    parts = field.components(x)
    torch.testing.assert_close(parts["d"], parts["g"], atol=1e-4, rtol=0)


def test_box_prior_is_the_oriented_box_distance():
    field = make_field("box")
    x = torch.randn(300, 3) * 5
    torch.testing.assert_close(field.far_prior(x), Box(BOX["box_center"], BOX["box_half_extents"])(x))


def test_centre_of_any_sign_and_shapes():
    field = ReDSDF(centre=(-3.0, 2.0, -7.5), bounding_radius=1.0, far_field="point",
                   network=NetworkConfig(hidden=16, layers=2))
    d = field(torch.randn(2, 5, 3))
    assert d.shape == (2, 5)
    assert torch.isfinite(d).all()


def test_articulated_field_needs_and_broadcasts_q():
    field = ReDSDF(centre=(0, 0, 0), bounding_radius=1.0, far_field="sphere", q_dim=2,
                   network=NetworkConfig(hidden=16, layers=2))
    x, q = torch.randn(4, 6, 3), torch.randn(4, 1, 2)
    assert field(x, q).shape == (4, 6)
    with pytest.raises(RedsdfError, match="articulated"):
        field(x)
    with pytest.raises(RedsdfError, match="q must have shape"):
        field(x, torch.randn(4, 1, 3))


def test_save_load_round_trip_gives_identical_outputs(tmp_path):
    field = make_field()
    path = tmp_path / "field.pt"
    save_field(field, path, {"object": "test"})
    loaded = load_field(path)
    x = torch.randn(100, 3)
    assert torch.equal(field(x), loaded(x))
    assert loaded.metadata["object"] == "test" and loaded.metadata["units"] == "m"
    assert not loaded.training


def test_bad_configuration_is_refused():
    with pytest.raises(RedsdfError, match="far_field"):
        ReDSDF(centre=(0, 0, 0), bounding_radius=1.0, far_field="banana")
    with pytest.raises(RedsdfError, match="oriented bounding box"):
        ReDSDF(centre=(0, 0, 0), bounding_radius=1.0, far_field="box")


def grid_field():
    torch.manual_seed(1)
    field = make_field(encoding=EncodingConfig(grid_levels=3, grid_max_resolution=16, grid_features=2),
                       grid_bounds=[[0.1, -1.4, -0.2], [0.9, -0.6, 0.6]]).double()
    for table in field.grid_parameters():
        table.data.uniform_(-1, 1)
    return field


def test_grid_features_gradient_matches_finite_differences():
    field = grid_field()
    x = torch.rand(64, 3, dtype=torch.float64) * 0.8 + torch.tensor([0.1, -1.4, -0.2], dtype=torch.float64)
    _, grad = field.distance_and_gradient(x)
    torch.testing.assert_close(grad, fd_jacobian(field, x, h=1e-7), atol=1e-5, rtol=1e-5)


def test_grid_features_interpolate_linearly_between_vertices_and_clamp_outside():
    from redsdf.fields.encoding import GridFeatures
    grid = GridFeatures([0, 0, 0], [1, 1, 1], levels=1, base_resolution=4, max_resolution=4, features=1).double()
    grid.tables[0].data = torch.arange(125, dtype=torch.float64).reshape(125, 1)  # value = 25 i + 5 j + k
    x = torch.tensor([[0.125, 0.25, 0.5], [2.0, -1.0, 0.5]], dtype=torch.float64)
    expected = torch.tensor([[25 * 0.5 + 5 * 1 + 2], [25 * 4 + 5 * 0 + 2]], dtype=torch.float64)
    torch.testing.assert_close(grid(x), expected)


def test_grid_field_round_trip(tmp_path):
    field = grid_field().float()
    save_field(field, tmp_path / "g.pt")
    x = torch.randn(50, 3)
    assert torch.equal(load_field(tmp_path / "g.pt")(x), field(x))


@pytest.mark.parametrize("far_field", ["box", "sphere"])
def test_screened_distance_is_exact_near_and_the_prior_beyond_the_cutoff(far_field):
    field = make_field(far_field)
    x = torch.randn(2000, 3) * 0.4 + torch.tensor([0.5, -1.0, 0.2])
    with torch.no_grad():
        parts, screened = field.components(x), field.screened_distance(x, cutoff=0.15)
    near = parts["g"] <= 0.15
    assert 0.1 < near.float().mean() < 0.9
    torch.testing.assert_close(screened[near], parts["d"][near], atol=1e-6, rtol=0)
    torch.testing.assert_close(screened[~near], parts["g"][~near])


@pytest.mark.parametrize("far_field", ["box", "sphere", "point"])
def test_the_far_bound_is_the_screened_distance_beyond_the_cutoff(far_field):
    """``far_bound`` is the prior (exact with a point prior), which is what the screened distance
    returns wherever the prior exceeds the cutoff: there a screen needs nothing more."""
    field = make_field(far_field)
    x = torch.randn(2000, 3) * 0.4 + torch.tensor([0.5, -1.0, 0.2])
    with torch.no_grad():
        bound, screened = field.far_bound(x), field.screened_distance(x, cutoff=0.15)
    beyond = bound > 0.15
    assert beyond.any()
    assert torch.equal(bound[beyond], screened[beyond])
    if far_field == "point":
        torch.testing.assert_close(bound, field.distance(x))


def test_screened_distance_passes_the_configuration_of_a_conditioned_rigid_field():
    field = make_field("box", q_dim=2)
    x = torch.randn(400, 3) * 0.4 + torch.tensor([0.5, -1.0, 0.2])
    q = torch.randn(400, 2)
    with torch.no_grad():
        parts, screened = field.components(x, q), field.screened_distance(x, q, cutoff=0.15)
    near = parts["g"] <= 0.15
    assert near.any()
    torch.testing.assert_close(screened[near], parts["d"][near], atol=1e-6, rtol=0)


def test_a_point_prior_is_no_lower_bound_so_it_is_never_screened():
    field = make_field("point")
    x = torch.randn(500, 3) + torch.tensor([0.5, -1.0, 0.2])
    with torch.no_grad():
        torch.testing.assert_close(field.screened_distance(x, cutoff=0.01), field.distance(x))
