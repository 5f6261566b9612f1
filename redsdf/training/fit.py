"""`redsdf train`: fit a field of any registered model to a dataset with Lightning, save the field file.

A run keeps its checkpoints and logs in a run folder (default: next to the output, named
``<output stem>_run``): ``checkpoints/last.ckpt`` is what ``resume=True`` continues from,
``checkpoints/best.ckpt`` the best validation error, ``logs/`` the CSV (and TensorBoard, when
installed) logs. Lightning's accelerator / devices / strategy / num_nodes pass through, so the
same call trains on many GPUs or nodes with DDP.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import logging
import math
import os
import pickle
import shutil
import time
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import Iterator

import lightning as L
import torch
from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint, TQDMProgressBar
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger
from lightning.pytorch.utilities.exceptions import MisconfigurationException

from redsdf._atomic import check_output_path
from redsdf._signals import signals_raise
from redsdf.data.dataset import PointDataset, read_dataset
from redsdf.data.torch_data import RandomBatches, SequentialBatches, split_rows, to_tensors
from redsdf.errors import Interrupted, RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.fields.io import save_field
from redsdf.training.config import TrainConfig
from redsdf.training.models import make_loss, model_spec
from redsdf.training.module import FieldModule


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def build_field(data: PointDataset, config: TrainConfig) -> DistanceField:
    """A fresh field of ``config.model`` sized to the dataset's object (see :mod:`redsdf.training.models`)."""
    return model_spec(config.model).build(data, config)


def _pose_table(field: DistanceField, data: PointDataset) -> torch.Tensor | None:
    """Link poses (C, L, 3, 4) of each dataset configuration for a kinematic field (FK once, not
    in every training step); None for other fields."""
    if not field.has_link_poses:
        return None
    with torch.no_grad():
        return field.link_poses(torch.as_tensor(data.configs, dtype=torch.float32))


def default_run_dir(output: Path) -> Path:
    return output.with_name(output.stem + "_run")


def cpu_cores() -> int:
    """The CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def check_accelerator(config: TrainConfig) -> None:
    """Refuse an accelerator this machine lacks, and more CPU processes (``devices``) than it has cores:
    each is a whole training process, so more of them only thrash."""
    gpu = torch.cuda.is_available()
    if config.accelerator in ("gpu", "cuda") and not gpu:
        raise RedsdfError(f"accelerator='{config.accelerator}' but torch sees no GPU on this machine: use "
                          "accelerator='cpu' (or 'auto')", params=("accelerator",))
    if not (config.accelerator == "cpu" or (config.accelerator == "auto" and not gpu)):
        return
    devices = config.devices
    if isinstance(devices, str):  # Lightning reads "auto" as one CPU process; anything else it checks itself
        devices = 1 if devices == "auto" else int(devices) if devices.isdigit() else 0
    cores = cpu_cores()
    if devices > cores:
        raise RedsdfError(f"devices={config.devices} on CPU: give a number of processes from 1 to this machine's "
                          f"{cores} cores (each device is one training process)", params=("devices",))


def check_resumable(checkpoint: Path, module: L.LightningModule) -> None:
    """Refuse a checkpoint that cannot be read or does not fit ``module`` (another model, sizes or dataset)."""
    try:
        state = torch.load(checkpoint, map_location="cpu", weights_only=True)["state_dict"]
        module.load_state_dict(state)
    except (RuntimeError, EOFError, pickle.UnpicklingError, OSError, ValueError, KeyError, TypeError,
            AttributeError, IndexError):
        raise RedsdfError(f"'{checkpoint}' cannot be resumed (damaged, or saved by a run with another model, sizes "
                          "or dataset): train again without resume=True, or give another run_dir",
                          params=("resume", "run_dir")) from None


class _FitStopped(BaseException):
    """A signal during ``trainer.fit``. Not a KeyboardInterrupt: Lightning answers those with
    ``sys.exit(1)``, while this one it passes on after its own cleanup."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def train_field(dataset_path: str | Path, output: str | Path, config: TrainConfig,
                run_dir: str | Path | None = None, resume: bool = False, progress: bool = True) -> dict:
    """Train a field on ``dataset_path``, save it to ``output``; returns the saved metadata.

    Raises :class:`RedsdfError` for bad input and when training diverges (a non-finite loss: no
    field is written), and :class:`~redsdf.errors.Interrupted` on SIGINT or SIGTERM, whose message
    says whether a checkpoint to resume from exists."""
    output = check_output_path(output)
    check_accelerator(config)
    run_dir = Path(run_dir) if run_dir else default_run_dir(output)
    last_ckpt = run_dir / "checkpoints" / "last.ckpt"
    if resume and not last_ckpt.is_file():
        raise RedsdfError(f"nothing to resume: '{last_ckpt}' does not exist (train once without resume=True)",
                          params=("resume",))
    if config.threads:
        torch.set_num_threads(config.threads)
    data = read_dataset(dataset_path)
    train_rows, val_rows = split_rows(data, config.val_fraction, config.seed)
    if len(val_rows) == 0 or len(train_rows) == 0:
        raise RedsdfError(f"dataset '{dataset_path}' is too small to split off validation points: generate more points")
    L.seed_everything(config.seed, verbose=False)
    field_model = build_field(data, config)
    train_set = RandomBatches(to_tensors(data, train_rows, _pose_table(field_model, data)), config.batch_size,
                              config.seed)
    val_set = SequentialBatches(to_tensors(data, val_rows), 65536)
    steps_per_epoch = len(train_set)
    max_steps = config.epochs * steps_per_epoch if config.epochs else None
    max_seconds = config.max_minutes * 60 if config.max_minutes else None
    module = FieldModule(field_model, make_loss(config), lr=config.lr, gate_lr_factor=config.gate_lr_factor,
                         gate_warmup=config.gate_warmup, grid_lr_factor=config.grid_lr_factor,
                         max_steps=max_steps, max_seconds=max_seconds)
    if resume:
        check_resumable(last_ckpt, module)
    best = ModelCheckpoint(dirpath=run_dir / "checkpoints", filename="best", monitor="val/mae_mm", mode="min",
                           save_top_k=1, save_last=True, enable_version_counter=False)
    callbacks = [best, EarlyStopping(monitor="val/mae_mm", mode="min", patience=config.patience)]
    if progress:
        callbacks.append(TQDMProgressBar(refresh_rate=20))
    loggers = [CSVLogger(run_dir, name="logs", version="")]
    if importlib.util.find_spec("tensorboard") is not None:
        loggers.append(TensorBoardLogger(run_dir, name="logs", version="", default_hp_metric=False))
    logging.getLogger("lightning.pytorch").setLevel(logging.WARNING)
    with warnings.catch_warnings(), _kept_only_to_resume(run_dir, last_ckpt):
        warnings.filterwarnings("ignore", module="lightning")
        try:
            trainer = L.Trainer(
                max_epochs=config.epochs if config.epochs else -1,
                max_time={"seconds": max_seconds} if max_seconds else None,
                accelerator=config.accelerator, devices=config.devices, strategy=config.strategy,
                num_nodes=config.num_nodes,
                callbacks=callbacks, logger=loggers, check_val_every_n_epoch=config.val_every_epochs,
                log_every_n_steps=50, enable_progress_bar=progress, enable_model_summary=False,
                num_sanity_val_steps=0, default_root_dir=run_dir,
            )
        except (MisconfigurationException, ValueError, RuntimeError) as err:
            raise RedsdfError(f"Lightning cannot set up this run ({str(err).strip().splitlines()[0]}): check "
                              "accelerator, devices, strategy and num_nodes",
                              params=("accelerator", "devices", "strategy", "num_nodes")) from None
        started = time.perf_counter()
        try:
            with signals_raise(exception=_FitStopped):
                trainer.fit(module, train_dataloaders=_loader(train_set), val_dataloaders=_loader(val_set),
                            ckpt_path=str(last_ckpt) if resume else None)
        except _FitStopped as stop:
            raise _interrupted(stop.signum, last_ckpt) from None
    wall_seconds = time.perf_counter() - started
    if best.best_model_path:
        state = torch.load(best.best_model_path, map_location="cpu", weights_only=True)["state_dict"]
        module.load_state_dict(state)
    val_mae = float(best.best_model_score) if best.best_model_score is not None else None
    if val_mae is None:  # the budget ended before the first validation: validate the final field once
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", module="lightning")
            val_mae = float(trainer.validate(module, dataloaders=_loader(val_set), verbose=False)[0]["val/mae_mm"])
    if not math.isfinite(val_mae):
        raise RedsdfError(f"training gave a field with validation error {val_mae} mm (diverged): lower lr, or "
                          "check the dataset", params=("lr",))
    metadata = {
        "object": str(data.attrs["source"]), "source_hash": str(data.attrs["source_hash"]),
        "centre": list(data.attrs["centre"]), "bounding_radius": float(data.attrs["bounding_radius"]),
        "training_data": str(Path(dataset_path).name), "training_data_sha256": file_sha256(Path(dataset_path)),
        "train": {**{k: v for k, v in asdict(config).items() if k != "loss"},
                  "loss": model_spec(config.model).loss_settings(config).as_dict(),
                  "steps": int(trainer.global_step), "wall_seconds_this_run": wall_seconds,
                  "best_val_mae_mm": val_mae},
    }
    if trainer.is_global_zero:
        save_field(module.field.cpu().eval(), output, metadata)
    return metadata


@contextlib.contextmanager
def _kept_only_to_resume(run_dir: Path, last_ckpt: Path) -> Iterator[None]:
    """Within this block, a failure (an error, a divergence, a signal) removes ``run_dir`` if this run
    made it and it holds no ``last_ckpt`` to resume from: a failed run leaves no files behind."""
    made = not run_dir.exists()
    try:
        yield
    except BaseException:
        if made and not last_ckpt.is_file():
            shutil.rmtree(run_dir, ignore_errors=True)
        raise


def _interrupted(signum: int, last_ckpt: Path) -> Interrupted:
    """The :class:`Interrupted` of a run stopped by ``signum``: resume from ``last_ckpt`` if it exists."""
    if last_ckpt.is_file():
        return Interrupted(signum, f"no field written; continue from '{last_ckpt}' with resume=True",
                           params=("resume",))
    return Interrupted(signum, "stopped before the first checkpoint: no field written, nothing to resume")


def _loader(dataset) -> torch.utils.data.DataLoader:
    return torch.utils.data.DataLoader(dataset, batch_size=None, num_workers=0)
