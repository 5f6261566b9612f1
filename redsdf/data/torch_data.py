"""Datasets in torch: tensors on a device, splits by configuration, random batches."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from redsdf.data.dataset import PointDataset


@dataclass
class PointTensors:
    """Columns of a :class:`PointDataset` as float32 tensors; ``q`` (N, Q) is each point's configuration.

    For kinematic fields, ``pose_table`` (C, L, 3, 4) holds the link poses of each of the
    dataset's configurations (computed once) and ``config`` (N,) each point's row in it;
    batches then carry ``poses`` (B, L, 3, 4), so training runs no FK per step.
    """

    points: torch.Tensor
    distance: torch.Tensor
    normal: torch.Tensor
    weight: torch.Tensor
    q: torch.Tensor
    config: torch.Tensor | None = None
    pose_table: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self.points)

    def batch(self, index: torch.Tensor) -> dict[str, torch.Tensor]:
        out = {"points": self.points[index], "distance": self.distance[index], "normal": self.normal[index],
               "weight": self.weight[index], "q": self.q[index]}
        if self.pose_table is not None:
            out["poses"] = self.pose_table[self.config[index]]
        return out


def to_tensors(data: PointDataset, rows: np.ndarray, pose_table: torch.Tensor | None = None) -> PointTensors:
    """The ``rows`` of ``data`` as :class:`PointTensors` (with the link ``pose_table`` (C, L, 3, 4) if given)."""
    def f32(a):
        return torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)
    return PointTensors(points=f32(data.points[rows]), distance=f32(data.distance[rows]),
                        normal=f32(data.normal[rows]), weight=f32(data.weight[rows]),
                        q=f32(data.configs[data.config_index[rows]]),
                        config=torch.as_tensor(data.config_index[rows], dtype=torch.long), pose_table=pose_table)


def split_rows(data: PointDataset, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Train and validation row indices, split by configuration.

    With several configurations, a ``val_fraction`` of them (at least one) is held out, so no
    configuration is in both splits. A rigid object has one configuration: its points are then
    split at random, the only split it allows.
    """
    rng = np.random.default_rng(seed)
    n_configs = len(data.configs)
    if n_configs >= 2:
        n_val = max(1, int(round(val_fraction * n_configs)))
        val_configs = rng.choice(n_configs, n_val, replace=False)
        is_val = np.isin(data.config_index, val_configs)
    else:
        is_val = rng.random(len(data)) < val_fraction
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


class RandomBatches(torch.utils.data.IterableDataset):
    """An endless-epoch stream of random batches (with replacement) from in-memory tensors.

    One epoch is ``len(tensors) // batch_size`` batches. Each data-parallel rank draws with
    its own generator (seed + rank), so ranks see different batches.
    """

    def __init__(self, tensors: PointTensors, batch_size: int, seed: int):
        super().__init__()
        self.tensors, self.batch_size, self.seed = tensors, batch_size, seed
        self.epoch = 0

    def __len__(self) -> int:
        return max(1, len(self.tensors) // self.batch_size)

    def __iter__(self):
        distributed = torch.distributed.is_available() and torch.distributed.is_initialized()
        rank = torch.distributed.get_rank() if distributed else 0
        gen = torch.Generator().manual_seed(self.seed + 1000003 * rank + 7919 * self.epoch)
        self.epoch += 1
        for _ in range(len(self)):
            yield self.tensors.batch(torch.randint(len(self.tensors), (self.batch_size,), generator=gen))


class SequentialBatches(torch.utils.data.IterableDataset):
    """All rows once, in order, in batches (validation)."""

    def __init__(self, tensors: PointTensors, batch_size: int):
        super().__init__()
        self.tensors, self.batch_size = tensors, batch_size

    def __len__(self) -> int:
        return -(-len(self.tensors) // self.batch_size)

    def __iter__(self):
        for start in range(0, len(self.tensors), self.batch_size):
            yield self.tensors.batch(torch.arange(start, min(start + self.batch_size, len(self.tensors))))
