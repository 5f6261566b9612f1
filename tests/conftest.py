import numpy as np
import pytest
import torch
import trimesh

from redsdf.errors import RedsdfError
from redsdf.kinematics import Robot, load_robot


@pytest.fixture(autouse=True)
def one_thread():
    """Every test runs on one torch thread (restored after it), which leaves the second core free."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(autouse=True)
def seeded_random():
    """Every test starts from the same torch and NumPy global seeds, whatever ran before it on its worker."""
    torch.manual_seed(0)
    np.random.seed(0)


@pytest.fixture
def box_mesh() -> trimesh.Trimesh:
    """A 0.4 x 0.3 x 0.2 m box centred at (0.1, -0.2, 0.3): its exact SDF is known in closed form."""
    return trimesh.creation.box(extents=(0.4, 0.3, 0.2),
                                transform=trimesh.transformations.translation_matrix((0.1, -0.2, 0.3)))


@pytest.fixture
def box_mesh_file(tmp_path, box_mesh) -> str:
    path = tmp_path / "box.stl"
    box_mesh.export(path)
    return str(path)


def box_sdf(points: np.ndarray, center=(0.1, -0.2, 0.3), half=(0.2, 0.15, 0.1)) -> np.ndarray:
    """Exact signed distance to the box of the ``box_mesh`` fixture."""
    excess = np.abs(points - np.asarray(center)) - np.asarray(half)
    return np.linalg.norm(np.maximum(excess, 0), axis=1) + np.minimum(excess.max(axis=1), 0)


def named_robot(name: str) -> Robot:
    """``load_robot(name)``, or skip the test with the install hint when the model's wheel is missing."""
    try:
        return load_robot(name)
    except RedsdfError as exc:
        if "pip install" in str(exc):
            pytest.skip(str(exc))
        raise


@pytest.fixture(scope="session")
def panda_arm() -> Robot:
    return named_robot("panda_arm")
