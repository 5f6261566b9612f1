"""Fields for the task tests: exact analytic stand-ins, and one tiny field trained for real."""

import pytest

from redsdf.data.dataset import write_dataset
from redsdf.data.generate import generate_mesh_dataset
from redsdf.data.meshes import make_table
from redsdf.data.sampling import SamplingConfig
from redsdf.envs.analytic import LinkSpheres, shelf_boxes, table_boxes
from redsdf.kinematics import load_robot


@pytest.fixture(scope="session")
def human_spheres():
    return LinkSpheres(load_robot("human"))


@pytest.fixture(scope="session")
def analytic_kwargs(human_spheres):
    """Constructor kwargs per task that replace the pretrained fields by analytic ones."""
    return {"navigation": {}, "table": {"table_field": table_boxes()}, "shelf": {"shelf_field": shelf_boxes()},
            "hri": {"table_field": table_boxes(), "human_field": human_spheres}, "airhockey": {}}


@pytest.fixture(scope="session")
def tiny_table_field(tmp_path_factory) -> str:
    """A table field trained for a few seconds by the real training code (inaccurate, but a real file)."""
    from redsdf.training.config import TrainConfig
    from redsdf.training.fit import train_field

    folder = tmp_path_factory.mktemp("tiny_table")
    data = generate_mesh_dataset(make_table(), SamplingConfig(surface=1000, near=3000, mid=1500, far=500),
                                 source="builtin:table", progress=False)
    write_dataset(folder / "table.h5", data)
    config = TrainConfig(max_minutes=0.1, epochs=2, batch_size=1024, hidden=32, layers=2, fourier_frequencies=2,
                         val_every_epochs=1, threads=1, accelerator="cpu", devices=1)
    train_field(folder / "table.h5", folder / "table.pt", config, progress=False)
    return str(folder / "table.pt")
