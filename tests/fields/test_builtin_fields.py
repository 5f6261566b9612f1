"""The pretrained builtin fields load from their shipped files, give the values they gave when
they were made (regression values below: a change of the field code that moves them changes
what every task keeps), carry a certificate, and are near the exact geometry."""

import numpy as np
import pytest
import torch

from redsdf import KinematicReDSDF, ReDSDF, load_field
from redsdf.fields.io import BUILTIN_FIELDS, FORMAT_VERSION, builtin_field_path, read_field_file

#: d (m), the screened d at a cutoff of 0.2 m and the gradient at fixed points x (m) and
#: configurations q (rad), computed from these files when they were made (2026-12-22)
EXPECTED = {'table': {'x': [[0.081, 0.163, 0.294],
                 [0.406, -0.244, 0.538],
                 [-0.569, 0.325, 0.863],
                 [0.894, 0.0, 0.375],
                 [0.0, 0.0, 2.407],
                 [2.438, 0.813, -0.438]],
           'q': None,
           'd': [0.404225, 0.105316, 0.112973, 0.441853, 1.656999, 1.934077],
           'screened': [0.404225, 0.105316, 0.112973, 0.293999, 1.656999, 1.934076],
           'grad': [[-0.24602, -0.10181, -0.65796],
                    [-0.85847, 0.32501, -0.07702],
                    [-0.00019, -3e-05, 0.9992],
                    [0.56629, -0.03957, -0.35949],
                    [0.0, 0.0, 1.0],
                    [0.95032, 0.21354, -0.22646]]},
 'shelf': {'x': [[0.075, 0.15, 0.525],
                 [0.374, -0.224, 0.75],
                 [-0.524, 0.299, 1.049],
                 [0.823, 0.0, 0.6],
                 [0.0, 0.0, 2.471],
                 [2.245, 0.748, -0.148]],
           'q': None,
           'd': [0.061117, 0.023136, 0.158676, 0.422962, 1.270999, 1.930344],
           'screened': [0.061117, 0.023136, 0.158676, 0.422999, 1.270999, 1.930344],
           'grad': [[-0.07747, -0.02223, -1.14082],
                    [-0.04645, -0.96787, -0.0068],
                    [-0.78128, 0.62432, -0.00018],
                    [1.00025, -1e-05, -1e-05],
                    [0.0, 0.0, 1.0],
                    [0.95579, 0.28389, -0.07667]]},
 'panda': {'x': [[0.164, 0.326, 0.287],
                 [0.809, -0.48, 0.771],
                 [-1.126, 0.649, 1.416],
                 [1.777, 0.003, 0.449],
                 [0.003, 0.003, 4.481],
                 [4.842, 1.616, -1.164],
                 [-0.011, -0.028, 0.11],
                 [0.276, -0.28, 0.486],
                 [0.202, -0.398, 0.206]],
           'q': [-2.7, -0.752, 1.581, -2.547, 1.48, 2.276, -1.746],
           'd': [0.270137,
                 0.622542,
                 1.556495,
                 1.438317,
                 3.802099,
                 5.056636,
                 -0.030144,
                 -0.009335,
                 0.008589],
           'screened': [0.270137,
                        0.496444,
                        1.537234,
                        1.363462,
                        3.757154,
                        5.020545,
                        -0.030144,
                        -0.009335,
                        0.008589],
           'grad': [[0.25824, 0.85657, -0.44677],
                    [0.80619, -0.37556, 0.45718],
                    [-0.65211, 0.34894, 0.67305],
                    [0.99946, -0.0188, -0.02687],
                    [-0.0863, 0.01382, 0.99617],
                    [0.88452, 0.26187, -0.38606],
                    [0.00761, 0.00383, 1.00565],
                    [0.55175, -0.51755, 0.7316],
                    [0.60043, 0.29253, -0.11569]]},
 'human': {'x': [[0.441, 0.169, 0.775],
                 [0.919, -0.428, 1.133],
                 [-0.513, 0.408, 1.61],
                 [1.635, -0.07, 0.894],
                 [0.322, -0.07, 3.877],
                 [3.902, 1.124, -0.299],
                 [0.021, -0.018, 1.048],
                 [0.093, -0.065, 1.62],
                 [0.294, 0.743, 1.342]],
           'q': [-0.904,
                 -0.297,
                 0.453,
                 0.55,
                 0.209,
                 0.273,
                 -0.005,
                 -0.105,
                 0.19,
                 0.583,
                 -0.657,
                 0.297,
                 -0.166,
                 -0.497,
                 1.005,
                 -2.595,
                 -0.566,
                 0.942,
                 2.484,
                 0.095,
                 0.501,
                 0.073,
                 -0.28,
                 -1.476,
                 0.801,
                 -1.172,
                 1.132,
                 1.64,
                 0.205,
                 0.336,
                 2.466,
                 -0.938,
                 -1.56,
                 0.307,
                 -1.26,
                 0.603],
           'd': [0.361939,
                 0.852489,
                 0.583331,
                 1.428696,
                 2.164211,
                 3.893773,
                 -0.027404,
                 -0.003377,
                 0.026623],
           'screened': [0.203456,
                        0.731943,
                        0.428807,
                        1.277923,
                        2.109633,
                        3.760992,
                        -0.027404,
                        -0.003376,
                        0.026623],
           'grad': [[0.99312, -0.0, -0.11727],
                    [0.79392, -0.4783, -0.3754],
                    [-0.13389, 0.81125, 0.56916],
                    [0.93825, -0.08606, -0.33509],
                    [0.06343, -0.06152, 0.99609],
                    [0.9091, 0.11, -0.4018],
                    [-0.20586, 0.10163, 1.11729],
                    [0.21168, -0.72125, 0.80149],
                    [0.02382, -0.38564, 0.46473]]},
 'tiago': {'x': [[-0.819, 0.37, -0.448],
                 [0.998, 0.861, 0.018],
                 [1.129, -1.324, 0.308],
                 [-1.049, -0.149, 1.689],
                 [-0.808, -1.344, 0.514],
                 [-0.904, -1.228, 1.041],
                 [-0.161, 0.138, 0.56],
                 [0.354, -0.108, 0.484],
                 [0.103, 0.342, 0.752]],
           'q': [0.223,
                 -0.603,
                 -0.972,
                 0.045,
                 0.594,
                 1.125,
                 1.275,
                 0.961,
                 0.123,
                 1.822,
                 4.644,
                 -3.027,
                 7.57,
                 0.053,
                 0.573,
                 0.138,
                 0.678,
                 0.425,
                 -0.21,
                 0.332,
                 0.022,
                 0.098,
                 0.527,
                 0.508,
                 0.483,
                 -0.122,
                 0.783,
                 0.77,
                 0.538,
                 0.511,
                 0.541,
                 0.305,
                 -0.382,
                 0.567,
                 0.413,
                 0.244,
                 0.382,
                 0.699,
                 0.734,
                 -0.149,
                 0.449,
                 0.253,
                 0.467,
                 0.265,
                 0.308,
                 0.699],
           'd': [0.797286,
                 1.044989,
                 1.470784,
                 1.001565,
                 0.903977,
                 0.738705,
                 0.010517,
                 0.188699,
                 0.203969],
           'screened': [0.707392,
                        0.946487,
                        1.36509,
                        0.959902,
                        0.876444,
                        0.706695,
                        0.010517,
                        0.188699,
                        0.203779],
           'grad': [[-0.75818, 0.31187, -0.57263],
                    [0.80621, 0.59163, 0.0],
                    [0.66084, -0.75053, 0.0],
                    [-0.6075, 0.46172, 0.64635],
                    [-0.55571, -0.63458, -0.53712],
                    [-0.75712, -0.64732, -0.08795],
                    [0.01938, 0.32907, -0.04153],
                    [0.35082, 0.00019, 0.93564],
                    [0.03845, 0.98679, -0.13056]]}}

CLASSES = {"table": ReDSDF, "shelf": ReDSDF, "panda": KinematicReDSDF, "human": KinematicReDSDF,
           "tiago": KinematicReDSDF}


@pytest.fixture(scope="module", params=BUILTIN_FIELDS)
def builtin(request):
    return request.param, load_field(f"builtin:{request.param}")


def test_every_builtin_is_a_current_format_file_with_a_certificate(builtin):
    name, field = builtin
    shipped = torch.load(builtin_field_path(name), weights_only=True)
    assert shipped["format_version"] == FORMAT_VERSION
    assert 0 < field.certified_overestimate < 0.05
    assert type(field) is CLASSES[name] and read_field_file(f"builtin:{name}")["class"] == CLASSES[name].__name__
    assert field.q_dim == (len(EXPECTED[name]["q"]) if EXPECTED[name]["q"] else 0)


def test_builtins_give_their_recorded_values(builtin):
    name, field = builtin
    ref = EXPECTED[name]
    x = torch.tensor(ref["x"])
    q = None if ref["q"] is None else torch.tensor(ref["q"])
    d, grad = field.distance_and_gradient(x, q)
    with torch.no_grad():
        screened = field.screened_distance(x, q, cutoff=0.2)
    torch.testing.assert_close(d, torch.tensor(ref["d"]), atol=2e-6, rtol=0)
    torch.testing.assert_close(screened, torch.tensor(ref["screened"]), atol=2e-6, rtol=0)
    torch.testing.assert_close(grad, torch.tensor(ref["grad"]), atol=2e-5, rtol=0)


def test_a_round_trip_through_the_current_format_keeps_every_value(builtin, tmp_path):
    from redsdf import save_field
    name, field = builtin
    save_field(field, tmp_path / "f.pt", field.metadata)
    again = load_field(tmp_path / "f.pt")
    assert torch.load(tmp_path / "f.pt", weights_only=True)["format_version"] == 2
    assert type(again) is type(field) and again.config == field.config
    x = torch.tensor(EXPECTED[name]["x"])
    q = None if EXPECTED[name]["q"] is None else torch.tensor(EXPECTED[name]["q"])
    assert torch.equal(again(x, q), field(x, q))


def test_builtins_are_near_the_exact_distance_close_to_the_object(builtin):
    name, field = builtin
    rng = np.random.default_rng(0)
    if field.q_dim:
        from redsdf.data.articulated import PosedRobot, union_signed_distance
        robot = field.links.robot
        q = torch.tensor(EXPECTED[name]["q"], dtype=torch.float64)
        posed = PosedRobot.of(robot)
        poses = posed.poses(robot, q)
        # points around the posed links: their box centres in the world, jittered by up to 15 cm
        centres = poses[:, :3, :3] @ np.stack([link.center for link in posed.links])[..., None]
        centres = centres[..., 0] + poses[:, :3, 3]
        x = centres[rng.integers(len(centres), size=400)] + rng.uniform(-0.15, 0.15, (400, 3))
        exact, _ = union_signed_distance(posed.links, poses, x)
        q_field = q.float()
    else:
        from redsdf.data.labels import exact_signed_distance
        from redsdf.data.meshes import load_mesh
        mesh = load_mesh(f"builtin:{name}")
        lower, upper = mesh.bounds
        x = rng.uniform(lower - 0.1, upper + 0.1, (400, 3))
        exact, _ = exact_signed_distance(mesh, x)
        q_field = None
    with torch.no_grad():
        d = field(torch.tensor(x, dtype=torch.float32), q_field).numpy()
    near = np.abs(exact) < 0.1
    assert near.sum() > 100
    assert np.abs(d - exact)[near].mean() < 0.01  # the shipped fields: a few mm near the surface
