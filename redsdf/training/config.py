"""Settings of a training run, declared once (no Lightning import: the CLI builds its options from here)."""

from __future__ import annotations

from dataclasses import dataclass, field

from redsdf.errors import RedsdfError
from redsdf.fields.config import EncodingConfig, GateConfig, NetworkConfig, check_settings, pick, setting
from redsdf.training.losses import LossWeights
from redsdf.training.models import MODELS, model_spec


def _per_model(key: str) -> str:
    return ", ".join(f"{name} {spec.defaults[key]}" for name, spec in MODELS.items())


@dataclass
class TrainConfig(NetworkConfig, EncodingConfig, GateConfig):
    """Everything `redsdf train` can set.

    The run's settings, and the ReDSDF hyper-parameters it inherits from :class:`~redsdf.fields.config.NetworkConfig`,
    :class:`~redsdf.fields.config.EncodingConfig` and :class:`~redsdf.fields.config.GateConfig`
    (one flat set of keywords; :attr:`network`, :attr:`encoding` and :attr:`gate` give them
    back as those dataclasses). Times in minutes; None means no limit.

    ``model`` names an entry of :data:`redsdf.training.models.MODELS`; ``lr``, ``hidden`` and
    ``layers`` left None take that model's defaults. The ReDSDF-only settings (encoding, gate,
    far field, kinematics, ``loss``) do not affect the baselines. ``far_field="auto"`` is the
    link-box prior for kinematic fields and the oriented box otherwise; ``kinematics`` (robot
    datasets only) builds a :class:`~redsdf.fields.kinematic.KinematicReDSDF`, one network of
    ``link_layers`` x ``link_hidden`` per link on the point in its frame, instead of one network
    fed q.
    """

    model: str = setting("redsdf", "redsdf, or a baseline: deepsdf, ecomann", choices=tuple(MODELS))
    max_minutes: float | None = setting(10.0, "training time budget, minutes (none: no limit)", above=0)
    epochs: int | None = setting(None, "epoch budget (an epoch = one pass worth of batches; none: no limit)",
                                  minimum=1)
    batch_size: int = setting(4096, "points per training step", minimum=1)
    lr: float | None = setting(None, f"learning rate (none: the model's: {_per_model('lr')})", above=0)
    gate_lr_factor: float = setting(10.0, "the gate head learns this many times faster than the trunk",
                                    minimum=0)
    gate_warmup: float = setting(0.1, "fraction of the budget before the gate starts to learn", minimum=0,
                                 maximum=1)
    val_fraction: float = setting(0.05, "share of the data held out for validation", above=0, below=1)
    val_every_epochs: int = setting(5, "epochs between validations", minimum=1)
    patience: int = setting(20, "early stopping: validations without improvement", minimum=1)
    seed: int = setting(0, "seed of the split, the batches and the initial weights", minimum=0,
                         maximum=2**32 - 1)
    hidden: int | None = setting(None, f"trunk width (none: the model's: {_per_model('hidden')})",
                                 minimum=1)
    layers: int | None = setting(None, f"trunk depth (none: the model's: {_per_model('layers')})",
                                 minimum=1)
    grid_padding: float = setting(0.3, "feature grids cover the oriented box grown by this much, m", minimum=0)
    grid_lr_factor: float = setting(10.0, "the feature grids learn this many times faster than the trunk",
                                    minimum=0)
    far_field: str = setting("auto", "far prior: auto (links for robot datasets, box otherwise), box (conservative), "
                             "sphere (||x-c||-r), point (the paper's ||x-c||), links (posed link boxes)",
                             choices=("auto", "box", "sphere", "point", "links"))
    kinematics: bool = setting(True, "robot datasets: one network per link on the point in its frame, not one "
                               "network fed the raw q")
    loss: LossWeights = field(default_factory=LossWeights)
    accelerator: str = setting("auto", "Lightning accelerator (cpu, gpu, auto)")
    devices: str | int = setting("auto", "Lightning devices (e.g. 1, 4, auto; on CPU at most the core count)",
                                    minimum=1)
    strategy: str = setting("auto", "Lightning strategy (e.g. ddp)")
    num_nodes: int = setting(1, "Lightning nodes", minimum=1)
    threads: int | None = setting(None, "torch CPU threads (none: torch's default)", minimum=1)

    def __post_init__(self):
        for key, value in model_spec(self.model).defaults.items():
            if getattr(self, key) is None:
                setattr(self, key, value)
        check_settings(self)
        if self.max_minutes is None and self.epochs is None:
            raise RedsdfError("give a budget: max_minutes and/or epochs", params=("max_minutes", "epochs"))
        for part in (NetworkConfig, EncodingConfig, GateConfig):  # building each checks its settings
            pick(part, self)

    @property
    def network(self) -> NetworkConfig:
        """The network sizes of the field (``hidden`` and ``layers`` after the model's defaults)."""
        return pick(NetworkConfig, self)

    @property
    def encoding(self) -> EncodingConfig:
        return pick(EncodingConfig, self)

    @property
    def gate(self) -> GateConfig:
        return pick(GateConfig, self)
