"""The arm's covering spheres bound its links' exact clearance; surface points do not."""

from __future__ import annotations

import numpy as np
import torch

from redsdf.kinematics import RobotPoints


def _clearance_to_plane(robot, q: torch.Tensor, normal: np.ndarray, links: list[str]) -> np.ndarray:
    """Exact lowest height (m) of each link's mesh above the plane through the origin with ``normal``."""
    meshes = robot.posed_link_meshes(q)
    return np.array([(np.asarray(meshes[name].vertices) @ normal).min() for name in links])


def test_spheres_never_overestimate_a_links_clearance_and_stick_out_at_most_the_protrusion(panda_arm):
    spheres = RobotPoints(panda_arm, spheres=0.02, exclude=("panda_link0",))
    points = RobotPoints(panda_arm, spheres=None, exclude=("panda_link0",))
    assert spheres.radii.shape == spheres.index.shape and (spheres.radii > 0).all()
    assert torch.equal(points.radii, torch.zeros_like(points.radii, dtype=torch.float64))
    rng = np.random.default_rng(0)
    q = panda_arm.sample_configurations(20, torch.Generator().manual_seed(1), dtype=torch.float64)
    worst_points = 0.0
    for qi in q:
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        exact = _clearance_to_plane(panda_arm, qi, normal, spheres.group_links)
        centres, _ = spheres(qi[None])
        bound = ((centres[0].numpy() @ normal) - spheres.radii.numpy()).min(axis=1)
        assert (bound <= exact + 0.003).all()  # conservative up to the gaps between the covered samples (< 3 mm)
        assert (bound >= exact - 0.02 - 1e-9).all()  # by at most the protrusion
        surface, _ = points(qi[None])
        worst_points = max(worst_points, float(((surface[0].numpy() @ normal).min(axis=1) - exact).max()))
    assert worst_points > 0.005  # the surface points overestimate some link's clearance by more than 5 mm


def test_positions_alone_are_the_points_of_the_points_and_jacobian(panda_arm):
    q = panda_arm.sample_configurations(5, torch.Generator().manual_seed(2), dtype=torch.float64)
    placement = torch.eye(4, dtype=torch.float64)
    placement[:3, :3] = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    placement[:3, 3] = torch.tensor([0.3, -0.2, 0.1])
    for spheres in (0.02, None):
        points = RobotPoints(panda_arm, spheres=spheres, exclude=("panda_link0",))
        fresh = points.positions(q)  # computed, no Jacobian
        x, _ = points(q)
        torch.testing.assert_close(fresh, x, atol=1e-12, rtol=0)
        assert points.positions(q) is x  # the last call's, at the same q
        torch.testing.assert_close(points.positions_in_frame(q[:2], placement), points.in_frame(q[:2], placement)[0],
                                   atol=1e-12, rtol=0)
