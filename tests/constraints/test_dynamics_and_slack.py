"""Control-affine helpers and slack dynamics."""

import math

import pytest
import torch

from redsdf.constraints import ControlAffine, Slack
from redsdf.errors import RedsdfError

D = torch.float64


def test_differential_drive_matches_the_unicycle():
    dyn = ControlAffine.differential_drive()
    s = torch.tensor([[0.0, 0.0, 0.0], [1.0, 2.0, math.pi / 2]], dtype=D)
    u = torch.tensor([[2.0, 0.5], [1.0, -1.0]], dtype=D)
    rate = dyn(s, u)
    assert torch.allclose(rate, torch.tensor([[2.0, 0.0, 0.5], [0.0, 1.0, -1.0]], dtype=D), atol=1e-12)
    assert dyn.input_matrix(s).shape == (2, 3, 2) and dyn.drift(s) is None


def test_single_and_double_integrator_steps():
    single = ControlAffine.single_integrator(2)
    s, u = torch.tensor([[1.0, 2.0]], dtype=D), torch.tensor([[0.5, -1.0]], dtype=D)
    assert torch.allclose(single.step(s, u, 0.1), torch.tensor([[1.05, 1.9]], dtype=D))
    double = ControlAffine.double_integrator(2)
    s2 = torch.tensor([[0.0, 0.0, 1.0, 0.0]], dtype=D)
    nxt = double.step(s2, u, 0.1)
    assert torch.allclose(nxt, torch.tensor([[0.105, -0.01, 1.05, -0.1]], dtype=D))
    assert double.config_dim == 2 and double.order == 2


def test_drift_and_input_matrix_are_used():
    dyn = ControlAffine(lambda s: -s, lambda s: 2 * torch.eye(2, dtype=s.dtype).expand(s.shape[0], 2, 2), 2, 2)
    s, u = torch.tensor([[1.0, -1.0]], dtype=D), torch.tensor([[1.0, 1.0]], dtype=D)
    assert torch.allclose(dyn(s, u), torch.tensor([[1.0, 3.0]], dtype=D))


@pytest.mark.parametrize("kind", ["exp", "linear", "softcorner"])
def test_slack_gain_is_increasing_and_vanishes_at_the_boundary(kind):
    slack = Slack(kind, beta=3.0, speed=2.0, tol=1e-6)
    mu = torch.linspace(0.0, 2.0, 201, dtype=D)
    gain = slack.gain(mu)
    assert gain[0] == pytest.approx(1e-6)
    assert (gain[1:] > gain[:-1]).all()
    assert torch.allclose(slack.mu(torch.tensor([-0.3, 0.2], dtype=D)), torch.tensor([0.3, 1e-6], dtype=D))
    if kind == "softcorner":
        assert gain[-1] < 2.0


def test_bad_dynamics_and_slack_arguments():
    with pytest.raises(RedsdfError, match="order"):
        ControlAffine(None, None, 2, 2, order=3)
    with pytest.raises(RedsdfError, match="even"):
        ControlAffine(None, None, 3, 1, order=2)
    with pytest.raises(RedsdfError, match="returned"):
        ControlAffine(lambda s: s[:, :1], None, 2, 2).drift(torch.zeros(1, 2))
    with pytest.raises(RedsdfError, match="beta"):
        Slack("exp", beta=0.0)
