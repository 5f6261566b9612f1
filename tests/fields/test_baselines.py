"""The DeepSDF and ECoMaNN baselines: protocol, architecture, save/load of every registry model, training."""

import numpy as np
import pytest
import torch
import trimesh
from torch.nn.utils import parametrize

from redsdf import RedsdfError
from redsdf.data.dataset import PointDataset, write_dataset
from redsdf.data.generate import generate_mesh_dataset
from redsdf.data.sampling import SamplingConfig
from redsdf.fields.baselines import DeepSDF, ECoMaNN
from redsdf.fields.io import load_field, save_field
from redsdf.training.config import TrainConfig
from redsdf.training.models import MODELS
from tests.helpers import fd_jacobian

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

CENTRE = (0.5, -1.0, 0.2)
SMALL = dict(hidden=32, layers=4)


def make(cls, **kw):
    torch.manual_seed(0)
    return cls(CENTRE, 0.4, **{**SMALL, **kw})


@pytest.mark.parametrize("cls", [DeepSDF, ECoMaNN])
def test_gradient_matches_finite_differences_and_shapes(cls):
    field = make(cls).double().eval()
    x = torch.randn(64, 3, dtype=torch.float64) * 0.5 + torch.tensor(CENTRE, dtype=torch.float64)
    d, grad = field.distance_and_gradient(x)
    assert d.shape == (64,) and grad.shape == (64, 3)
    torch.testing.assert_close(grad, fd_jacobian(field, x), atol=1e-6, rtol=1e-5)
    assert field(torch.randn(2, 5, 3, dtype=torch.float64)).shape == (2, 5)


@pytest.mark.parametrize("cls", [DeepSDF, ECoMaNN])
def test_articulated_baselines_need_and_broadcast_q(cls):
    field = make(cls, q_dim=2).eval()
    x, q = torch.randn(4, 6, 3), torch.randn(4, 1, 2)
    assert field(x, q).shape == (4, 6)
    with pytest.raises(RedsdfError, match="articulated"):
        field(x)


def test_deepsdf_architecture_skip_weight_norm_dropout_and_tanh_bound():
    field = make(DeepSDF, hidden=64, layers=6, skip_layer=3, dropout=0.5)
    assert field.hidden_layers[2].out_features == 64 - 3  # room for the re-injected input
    assert field.hidden_layers[3].in_features == 64
    assert all(parametrize.is_parametrized(layer, "weight") for layer in [*field.hidden_layers, field.output_layer])
    x = torch.randn(200, 3)
    assert not torch.equal(field(x), field(x))  # dropout in train mode
    field.eval()
    assert torch.equal(field(x), field(x))
    far = torch.tensor(CENTRE) + 100.0 * torch.nn.functional.normalize(torch.randn(500, 3), dim=-1)
    assert field(far).abs().max() < 0.4  # |d| < r everywhere: tanh output, scaled by the radius
    assert make(DeepSDF, layers=8).skip_layer == 4  # the original's layer 4 of 8
    with pytest.raises(RedsdfError, match="skip_layer"):
        make(DeepSDF, layers=4, skip_layer=4)


def test_ecomann_without_batch_norm_round_trips(tmp_path):
    field = make(ECoMaNN, batch_norm=False).eval()
    assert not any(isinstance(m, torch.nn.BatchNorm1d) for m in field.modules())
    save_field(field, tmp_path / "e.pt")
    x = torch.randn(20, 3)
    assert torch.equal(load_field(tmp_path / "e.pt")(x), field(x))


def test_ecomann_distance_is_h_and_eval_queries_do_not_depend_on_the_batch():
    field = make(ECoMaNN)
    field(torch.randn(256, 3) + torch.tensor(CENTRE))  # train mode: batch statistics move the running ones
    field.eval()
    x = torch.randn(50, 3)
    parts = field.components(x)
    assert torch.equal(parts["d"], parts["h"][:, 0])
    torch.testing.assert_close(field(x[:3]), field(x)[:3])


def tiny_dataset(q_dim: int = 0) -> PointDataset:
    rng = np.random.default_rng(0)
    n = 64
    normal = rng.normal(size=(n, 3))
    return PointDataset(points=rng.normal(size=(n, 3)), distance=rng.normal(size=n) * 0.1,
                        normal=normal / np.linalg.norm(normal, axis=1, keepdims=True), weight=np.ones(n),
                        region=np.zeros(n, np.uint8), config_index=np.zeros(n, np.int32), configs=np.zeros((1, q_dim)),
                        attrs={"centre": list(CENTRE), "bounding_radius": 0.4, "box_center": list(CENTRE),
                               "box_half_extents": [0.3, 0.2, 0.1], "box_rotation": np.eye(3).tolist()})


@pytest.mark.parametrize("model", list(MODELS))
def test_every_registry_model_round_trips_through_save_and_load(model, tmp_path):
    from redsdf.training.fit import build_field
    torch.manual_seed(0)
    field = build_field(tiny_dataset(), TrainConfig(model=model, max_minutes=1, hidden=32, layers=4))
    assert isinstance(field, MODELS[model].field_classes)
    field(torch.randn(128, 3))  # one train-mode pass: batch-norm running statistics are no longer the init
    field.eval()
    save_field(field, tmp_path / "f.pt", {"object": "test"})
    loaded = load_field(tmp_path / "f.pt")
    assert type(loaded) is type(field) and not loaded.training and loaded.config == field.config
    x = torch.randn(100, 3)
    assert torch.equal(loaded(x), field(x))
    torch.testing.assert_close(loaded.distance_and_gradient(x)[1], field.distance_and_gradient(x)[1], rtol=0, atol=0)


def test_unknown_model_is_refused_in_one_line():
    with pytest.raises(RedsdfError, match="unknown model 'pointnet': choose one of redsdf, deepsdf, ecomann"):
        TrainConfig(model="pointnet")


@pytest.fixture(scope="module")
def sphere_dataset(tmp_path_factory):
    """A 0.3 m sphere about the origin: 5100 exactly labelled points, few far ones."""
    path = tmp_path_factory.mktemp("sphere") / "sphere.h5"
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    write_dataset(path, generate_mesh_dataset(mesh, SamplingConfig(surface=500, near=3000, mid=1500, far=100),
                                              source="sphere", progress=False))
    return path


def near_error(field) -> float:
    """MAE (m) at 1000 points within 5 cm of the sphere (the exact distance is ||x|| - 0.3)."""
    rng = np.random.default_rng(1)
    directions = rng.normal(size=(1000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = rng.uniform(0.25, 0.35, (1000, 1))
    x = torch.tensor(directions * radii, dtype=torch.float32)
    with torch.no_grad():
        return float((field.eval()(x) - torch.tensor(radii[:, 0] - 0.3, dtype=torch.float32)).abs().mean())


@pytest.mark.parametrize("model", ["deepsdf", "ecomann"])
def test_baseline_trains_in_seconds_on_a_sphere_and_its_error_drops(model, sphere_dataset, tmp_path):
    from redsdf.data.dataset import read_dataset
    from redsdf.training.fit import build_field, train_field
    config = TrainConfig(model=model, max_minutes=None, epochs=80, hidden=64, layers=4, batch_size=512, threads=1,
                         lr=2e-3)
    torch.manual_seed(config.seed)
    before = near_error(build_field(read_dataset(sphere_dataset), config))
    meta = train_field(sphere_dataset, tmp_path / "f.pt", config, progress=False)
    field = load_field(tmp_path / "f.pt")
    after = near_error(field)
    assert type(field).__name__ in [cls.__name__ for cls in MODELS[model].field_classes]
    assert meta["train"]["model"] == model and meta["train"]["steps"] > 600
    assert after < 0.8 * before, (before, after)  # short runs: dropout / batch norm keep the baselines slow


def test_redsdf_learns_a_compact_object_whose_surface_reaches_the_bounding_radius(sphere_dataset, tmp_path):
    """The gate warm-up keeps ReDSDF's gate from closing before f learns (it did on this sphere)."""
    from redsdf.data.dataset import read_dataset
    from redsdf.training.fit import build_field, train_field
    config = TrainConfig(max_minutes=None, epochs=80, hidden=64, layers=4, batch_size=512, threads=1)
    torch.manual_seed(config.seed)
    before = near_error(build_field(read_dataset(sphere_dataset), config))
    train_field(sphere_dataset, tmp_path / "f.pt", config, progress=False)
    field = load_field(tmp_path / "f.pt")
    assert near_error(field) < 0.25 * before
    surface = torch.nn.functional.normalize(torch.randn(200, 3), dim=-1) * 0.3
    assert field.components(surface)["sigma"].mean() < 0.1  # the network, not the prior, owns the surface
