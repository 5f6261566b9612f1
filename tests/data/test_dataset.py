import h5py
import numpy as np
import pytest

from redsdf import RedsdfError
from redsdf.data.dataset import read_dataset, write_dataset
from redsdf.data.generate import generate_mesh_dataset
from redsdf.data.sampling import SamplingConfig
from redsdf.data.torch_data import PointDataset, split_rows


@pytest.fixture
def small_dataset(box_mesh):
    sampling = SamplingConfig(surface=100, near=300, mid=200, far=100)
    return generate_mesh_dataset(box_mesh, sampling, "box", progress=False)


def test_round_trip_keeps_columns_and_attributes(tmp_path, small_dataset):
    path = tmp_path / "d.h5"
    write_dataset(path, small_dataset)
    back = read_dataset(path)
    np.testing.assert_allclose(back.points, small_dataset.points, atol=1e-6)
    np.testing.assert_allclose(back.distance, small_dataset.distance, atol=1e-6)
    assert back.attrs["source_hash"] == small_dataset.attrs["source_hash"]
    assert back.attrs["generator"] == small_dataset.attrs["generator"]
    assert back.q_dim == 0 and len(back.configs) == 1
    assert [p.name for p in tmp_path.iterdir()] == ["d.h5"]  # no temporary files left behind


def test_missing_column_and_corrupt_file_are_reported(tmp_path, small_dataset):
    path = tmp_path / "d.h5"
    write_dataset(path, small_dataset)
    with h5py.File(path, "a") as f:
        del f["normal"]
    with pytest.raises(RedsdfError, match="lacks column"):
        read_dataset(path)
    truncated = tmp_path / "t.h5"
    write_dataset(truncated, small_dataset)
    truncated.write_bytes(truncated.read_bytes()[:2000])
    with pytest.raises(RedsdfError):
        read_dataset(truncated)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(RedsdfError, match="not a redsdf dataset"):
        read_dataset(other)


def test_output_in_a_missing_folder_fails_before_writing(tmp_path, small_dataset):
    with pytest.raises(RedsdfError, match="does not exist"):
        write_dataset(tmp_path / "nope" / "d.h5", small_dataset)


def test_failed_write_leaves_no_partial_file(tmp_path, small_dataset):
    broken = PointDataset(**{**small_dataset.__dict__, "attrs": {**small_dataset.attrs, "bad": object()}})
    with pytest.raises(TypeError):
        write_dataset(tmp_path / "d.h5", broken)
    assert list(tmp_path.iterdir()) == []


def test_split_is_by_configuration_when_there_are_several(small_dataset):
    rng = np.random.default_rng(0)
    n = len(small_dataset)
    data = PointDataset(**{**small_dataset.__dict__, "config_index": rng.integers(0, 10, n).astype(np.int32),
                           "configs": rng.normal(size=(10, 2))})
    train, val = split_rows(data, 0.2, seed=0)
    assert set(data.config_index[train]).isdisjoint(data.config_index[val])
    assert len(set(data.config_index[val])) == 2 and len(train) + len(val) == n
