"""Training configuration: JSON presets a maintainer can copy and edit.

``training/presets/<name>.json`` holds every field of :class:`TrainConfig`; a preset may
name another as ``"base"`` and override some fields. ``load_config("cpu")`` or
``load_config("path/to/my.json")``; unknown keys are an error, so a typo never passes
silently.
"""

from __future__ import annotations

import errno
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from pupil_gazecorr.core.atomic import read_json
from pupil_gazecorr.core.errors import FormatError
from pupil_gazecorr.core.validate import check_number

PRESETS = Path(__file__).with_name("presets")


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run (all of it is saved in the run folder).

    Network: ``layers`` hidden fully connected layers of ``units``, ``activation``
    (leaky_relu | relu | gelu | tanh), ``dropout``, ``residual`` (on the angular part),
    ``representation`` (angular | cartesian). Loss: ``loss`` (mse | mae), ``d_weight``
    (weight of the distance output against the angles, in normalised units).
    Data: ``augment_count`` orientations per fixation within ``augment_max_deg``,
    ``samples_per_epoch`` (0: all samples every epoch), ``val_fraction`` and
    ``val_block_mm`` (validation by location). Optimiser: Adam with ``lr``,
    ``weight_decay``, cosine decay to ``lr_min`` over ``epochs`` (or over ``max_minutes``,
    whichever comes first); ``batch_size``; early stopping after ``patience`` validations
    without improvement; ``max_minutes`` stops a run on time (0: no limit);
    ``validate_every`` epochs; ``seed``.
    """

    name: str = "custom"
    layers: int = 6
    units: int = 128
    activation: str = "leaky_relu"
    dropout: float = 0.0
    residual: bool = True
    representation: str = "angular"
    loss: str = "mse"
    d_weight: float = 0.25
    augment_count: int = 201
    augment_max_deg: float = 60.0
    keep_original: bool = True
    samples_per_epoch: int = 0
    val_fraction: float = 0.15
    val_block_mm: float = 150.0
    batch_size: int = 4096
    epochs: int = 60
    lr: float = 2e-3
    lr_min: float = 1e-5
    weight_decay: float = 0.0
    patience: int = 10
    validate_every: int = 1
    max_minutes: float = 0.0
    seed: int = 0
    threads: int = 2

    def replace(self, **changes) -> TrainConfig:
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict, where: str = "config") -> TrainConfig:
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(data) - set(known) - {"base", "description"})
        if unknown:
            raise FormatError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; "
                              f"known: {', '.join(known)}")
        out = {}
        for k, v in data.items():
            if k in ("base", "description"):
                continue
            typ = type(getattr(cls(), k))
            if typ is bool and not isinstance(v, bool):
                raise FormatError(f"{where}: key {k!r} must be true or false, got {v!r}")
            if typ in (int, float) and not isinstance(v, (int, float)) or \
                    typ is int and isinstance(v, float) and not v.is_integer() or \
                    typ is not bool and isinstance(v, bool):
                raise FormatError(f"{where}: key {k!r} must be {typ.__name__}, got {v!r}")
            if typ is str and not isinstance(v, str):
                raise FormatError(f"{where}: key {k!r} must be a string, got {v!r}")
            try:
                out[k] = typ(v)
            except (TypeError, ValueError) as exc:
                raise FormatError(f"{where}: key {k!r} must be {typ.__name__}, got {v!r}") from exc
        cfg = cls(**out)
        cfg.check(where)
        return cfg

    def check(self, where: str = "config") -> None:
        choices = {"activation": ("leaky_relu", "relu", "gelu", "tanh"),
                   "representation": ("angular", "cartesian"), "loss": ("mse", "mae")}
        for k, allowed in choices.items():
            if getattr(self, k) not in allowed:
                raise FormatError(f"{where}: {k} must be one of {', '.join(allowed)}, "
                                  f"got {getattr(self, k)!r}")
        if self.layers < 1 or self.units < 1 or self.batch_size < 1 or self.epochs < 1:
            raise FormatError(f"{where}: layers, units, batch_size and epochs must be ≥ 1")
        if not 0.0 <= self.dropout < 1.0 or not 0.0 <= self.val_fraction < 1.0:
            raise FormatError(f"{where}: dropout and val_fraction must be in [0, 1)")
        for key, (lo, hi) in _RANGES.items():
            check_number(getattr(self, key), f"key {key!r}", lo, hi, where=where)
        if self.lr <= 0.0 or self.val_block_mm <= 0.0:
            raise FormatError(f"{where}: lr and val_block_mm must be > 0")


#: Sane bounds (inclusive) of the numeric fields: finite, and nothing a typo makes absurd.
_RANGES: dict[str, tuple[float, float]] = {
    "layers": (1, 100), "units": (1, 65_536), "dropout": (0.0, 0.99), "d_weight": (0.0, 1e3),
    "augment_count": (0, 100_000), "augment_max_deg": (0.0, 180.0),
    "samples_per_epoch": (0, 10**9), "val_fraction": (0.0, 0.99),
    "val_block_mm": (0.0, 1e5), "batch_size": (1, 10**7), "epochs": (1, 10**6),
    "lr": (0.0, 10.0), "lr_min": (0.0, 10.0), "weight_decay": (0.0, 10.0),
    "patience": (0, 10**6), "validate_every": (1, 10**6), "max_minutes": (0.0, 1e5),
    "seed": (0, 2**32 - 1), "threads": (1, 1024),
}


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESETS.glob("*.json"))


def load_config(name_or_path: str | Path, **overrides) -> TrainConfig:
    """A preset by name (``paper``, ``cpu``, …) or a JSON file; ``overrides`` win."""
    p = Path(name_or_path)
    if not p.suffix:
        p = PRESETS / f"{name_or_path}.json"
        if not p.is_file():
            raise FileNotFoundError(f"no preset {str(name_or_path)!r}; presets: "
                                    f"{', '.join(preset_names())} (or give a .json path)")
    data = _read(p)
    seen = {p.resolve()}
    while "base" in data:
        if not isinstance(data["base"], str) or not data["base"]:
            raise FormatError(f"{p}: 'base' must name a preset or a .json file, "
                              f"got {data['base']!r}")
        bp = Path(data["base"])
        bp = bp if bp.suffix else PRESETS / f"{bp}.json"
        bp = bp if bp.is_absolute() else (p.parent / bp if not bp.is_file() else bp)
        if bp.resolve() in seen:
            raise FormatError(f"{p}: circular 'base' chain")
        seen.add(bp.resolve())
        base = _read(bp)
        data = {**base, **{k: v for k, v in data.items() if k != "base"}}
        if "base" not in base:
            data.pop("base", None)
    data.update({k: v for k, v in overrides.items() if v is not None})
    return TrainConfig.from_dict(data, str(p))


def _read(p: Path) -> dict:
    if not p.exists():      # a missing config or base stays a FileNotFoundError
        raise FileNotFoundError(errno.ENOENT, "no such config file", str(p))
    return read_json(p)
