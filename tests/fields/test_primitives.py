import numpy as np
import pytest
import torch

from redsdf import Box, Capsule, Plane, RedsdfError, Sphere
from tests.conftest import box_sdf
from tests.helpers import fd_jacobian


def test_box_matches_closed_form_inside_and_outside():
    box = Box(center=(0.1, -0.2, 0.3), half_extents=(0.2, 0.15, 0.1)).double()
    x = torch.rand(2000, 3, dtype=torch.float64) * 2 - 1
    np.testing.assert_allclose(box(x).numpy(), box_sdf(x.numpy()), atol=1e-7)  # parameters stored as float32


def test_rotated_box_is_the_rotated_axis_aligned_box():
    angle = 0.7
    rot = torch.tensor([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]],
                       dtype=torch.float32)
    rotated = Box(center=(0, 0, 0), half_extents=(0.3, 0.1, 0.2), rotation=rot)
    axis_aligned = Box(center=(0, 0, 0), half_extents=(0.3, 0.1, 0.2))
    local = torch.randn(500, 3)
    torch.testing.assert_close(rotated(local @ rot.T), axis_aligned(local), atol=1e-5, rtol=0)


def test_sphere_capsule_plane_known_values():
    assert Sphere((1, 0, 0), 0.5)(torch.tensor([3.0, 0, 0])).item() == pytest.approx(1.5)
    capsule = Capsule((0, 0, 0), (1, 0, 0), 0.1)
    values = capsule(torch.tensor([[0.5, 0.3, 0.0], [-0.3, 0.0, 0.0], [0.5, 0.0, 0.0]]))
    torch.testing.assert_close(values, torch.tensor([0.2, 0.2, -0.1]))
    assert Plane((0, 0, 2), 0.5)(torch.tensor([0.0, 0.0, 1.5])).item() == pytest.approx(1.0)


@pytest.mark.parametrize("field", [Sphere((0.1, 0.2, 0.3), 0.4), Box((0, 0, 0), (0.3, 0.2, 0.1)),
                                   Capsule((0, 0, 0), (0.5, 0.2, 0), 0.1), Plane((1, 1, 0), 0.2)])
def test_gradient_matches_finite_differences(field):
    field = field.double()
    x = torch.randn(200, 3, dtype=torch.float64)
    d, grad = field.distance_and_gradient(x)
    torch.testing.assert_close(d, field(x))
    torch.testing.assert_close(grad, fd_jacobian(field, x), atol=1e-6, rtol=1e-5)


def test_primitive_keeps_dtype_and_broadcasts_leading_dimensions():
    x = torch.randn(4, 5, 3, dtype=torch.float64)
    d = Sphere().double()(x)
    assert d.shape == (4, 5) and d.dtype == torch.float64


@pytest.mark.parametrize("make", [lambda: Sphere(radius=-1), lambda: Box(half_extents=(1, 0, 1)),
                                  lambda: Plane(normal=(0, 0, 0)), lambda: Sphere(center=(0, 0))])
def test_bad_parameters_raise_clear_errors(make):
    with pytest.raises(RedsdfError):
        make()


@pytest.mark.parametrize("bad", [torch.zeros(5, 2), torch.tensor([[0.0, float("nan"), 0.0]]), torch.tensor(1.0)])
def test_bad_points_raise_clear_errors(bad):
    with pytest.raises(RedsdfError):
        Sphere()(bad)


@pytest.mark.parametrize("field", [Sphere((0.1, 0.2, 0.3), 0.4), Capsule((0, 0, 0), (0.5, 0.2, 0), 0.1),
                                   Plane((1, 1, 0), 0.2),
                                   Box((0.1, 0, 0), (0.3, 0.2, 0.1),
                                       torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]))])
def test_closed_form_gradient_equals_autograd_inside_and_outside(field):
    field = field.double()
    x = torch.randn(500, 3, dtype=torch.float64) * 0.4
    d, grad = field.distance_and_gradient(x)
    d_auto, grad_auto = field.distance_and_gradient(x, create_graph=True)
    torch.testing.assert_close(d, d_auto.detach())
    torch.testing.assert_close(grad, grad_auto.detach(), atol=1e-9, rtol=1e-9)
    assert not grad.requires_grad


@pytest.mark.parametrize("field", [Sphere((0.1, 0.2, 0.3), 0.4), Capsule((0, 0, 0), (0.5, 0.2, 0), 0.1),
                                   Plane((1, 1, 0), 0.2),
                                   Box((0.1, 0, 0), (0.3, 0.2, 0.1),
                                       torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]))])
def test_numpy_closed_form_equals_the_torch_closed_form_inside_and_outside(field):
    x = np.random.default_rng(0).normal(size=(4, 250, 3)) * 0.4
    d_torch, grad_torch = (t.numpy() for t in field.double().closed_form(torch.as_tensor(x)))
    d, grad = field.float().numpy_closed_form(x)
    np.testing.assert_allclose(d, d_torch, atol=1e-12, rtol=0)
    np.testing.assert_allclose(grad, grad_torch, atol=1e-6, rtol=0)  # a unit offset: rounding / |offset|
    d_only, none = field.numpy_closed_form(x, gradient=False)
    assert none is None and np.array_equal(d_only, d)
