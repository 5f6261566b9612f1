"""What the rigid ReDSDF and the KinematicReDSDF share: the bounded gate, the plain config that
rebuilds the field, the protocol's link-pose methods, and one-line errors for bad settings."""

import json

import pytest
import torch

from redsdf import EncodingConfig, GateConfig, KinematicReDSDF, NetworkConfig, ReDSDF, RedsdfError
from redsdf.fields.gate import BoundedGate
from redsdf.fields.io import upgrade_v1


@pytest.fixture(scope="module")
def kinematic():
    from redsdf.fields.kinematic import link_priors
    from redsdf.kinematics import load_robot
    torch.manual_seed(0)
    field = KinematicReDSDF([0.0, 0.0, 0.5], 1.0, 7, {"robot": "panda_arm", **link_priors(load_robot("panda_arm"))},
                            network=NetworkConfig(link_hidden=16, link_layers=2))
    torch.nn.init.normal_(field.distance_head[-1].weight, std=0.3)
    return field


@pytest.fixture(scope="module")
def rigid():
    torch.manual_seed(0)
    field = ReDSDF((0.5, -1.0, 0.2), 0.4, (0.5, -1.0, 0.2), (0.3, 0.2, 0.1), q_dim=0,
                   network=NetworkConfig(hidden=16, layers=2), gate=GateConfig(rho_max=None))
    torch.nn.init.normal_(field.gate_head[-1].weight, std=0.3)
    return field


@pytest.mark.parametrize("gate", [GateConfig(), GateConfig(rho_max=None, rho_min=0.2, alpha_min=0.0)])
def test_the_gate_starts_at_its_initial_values_and_stays_within_its_bounds(gate):
    unit = torch.tensor([0.5, 2.0])
    head = torch.nn.Linear(4, 2)
    bounded = BoundedGate(gate)
    bounded.init_head(head)
    alpha, rho = bounded.sharpness_and_radius(head(torch.randn(2, 4)), unit)
    torch.testing.assert_close(alpha, gate.alpha_init / unit)
    torch.testing.assert_close(rho, gate.rho_init * unit)
    alpha, rho = bounded.sharpness_and_radius(torch.randn(1000, 2, 2) * 20, unit)
    assert (alpha >= gate.alpha_min / unit).all() and (rho >= gate.rho_min * unit).all()
    if gate.rho_max is not None:
        assert (rho <= gate.rho_max * unit).all()
    clipped = bounded.clip(torch.randn(100, 3) * 10)
    assert (torch.linalg.vector_norm(clipped, dim=-1) <= gate.input_clip + 1e-6).all()


@pytest.mark.parametrize("name", ["rigid", "kinematic"])
def test_the_plain_config_rebuilds_the_same_field(name, request):
    field = request.getfixturevalue(name)
    config = json.loads(json.dumps(field.config))  # plain values only
    again = type(field)(**config)
    again.load_state_dict(field.state_dict())
    assert again.config == field.config
    x = torch.randn(20, 3) * 0.5
    q = field.links.robot.home if field.q_dim else None
    assert torch.equal(again(x, q), field(x, q))


def test_link_poses_are_the_kinematic_fields_own(rigid, kinematic):
    x = torch.randn(3, 20, 3) * 0.5
    q = kinematic.links.robot.sample_configurations(3, generator=torch.Generator().manual_seed(1))[:, None]
    assert kinematic.has_link_poses and not rigid.has_link_poses
    torch.testing.assert_close(kinematic.distance_at_poses(x, kinematic.link_poses(q)), kinematic(x, q))
    with pytest.raises(RedsdfError, match="ReDSDF has no link poses"):
        rigid.link_poses(q)


def test_bad_settings_are_one_line_errors_that_name_the_setting():
    with pytest.raises(RedsdfError, match=r"unknown GateConfig settings \['alpha'\]"):
        ReDSDF((0, 0, 0), 1.0, far_field="point", gate={"alpha": 1.0})
    with pytest.raises(RedsdfError, match="0 <= alpha_min < alpha_init") as err:
        GateConfig(alpha_init=5.0)
    assert err.value.params == ("alpha_min", "alpha_init")
    with pytest.raises(RedsdfError, match="link_layers must be a whole number >= 1"):
        NetworkConfig(link_layers=0)
    with pytest.raises(RedsdfError, match="fourier_frequencies must be a whole number >= 0"):
        EncodingConfig(fourier_frequencies=-1)


def test_a_format_1_config_maps_onto_the_two_classes_with_that_formats_defaults():
    name, config = upgrade_v1("ReDSDF", {"centre": [0, 0, 0], "bounding_radius": 1.0, "far_field": "point",
                                         "hidden": 64, "grid_levels": 2})
    assert name == "ReDSDF" and config["network"] == {"hidden": 64, "layers": 4}
    # a key the file lacks takes the format-1 constructor's default, not today's
    assert config["encoding"] == {"fourier_frequencies": 6, "grid_levels": 2, "grid_max_resolution": 128,
                                  "grid_features": 4}
    assert ReDSDF(**config).encoding == EncodingConfig(**config["encoding"])
    kinematics = {"robot": "panda_arm", "links": []}
    name, config = upgrade_v1("ReDSDF", {"centre": [0, 0, 0], "bounding_radius": 1.0, "q_dim": 7, "hidden": 32,
                                         "layers": 2, "far_field": "links", "kinematics": kinematics})
    assert name == "KinematicReDSDF" and config["network"] == {"link_hidden": 32, "link_layers": 2}
    assert config["kinematics"] == kinematics and "far_field" not in config
    assert upgrade_v1("DeepSDF", {"hidden": 8}) == ("DeepSDF", {"hidden": 8})


def test_a_file_of_a_newer_format_asks_for_a_newer_redsdf(tmp_path, rigid):
    from redsdf import load_field, save_field
    save_field(rigid, tmp_path / "f.pt")
    payload = torch.load(tmp_path / "f.pt", weights_only=True)
    torch.save({**payload, "format_version": 3}, tmp_path / "g.pt")
    with pytest.raises(RedsdfError, match="format version 3, this redsdf reads 1 and 2: upgrade redsdf"):
        load_field(tmp_path / "g.pt")
