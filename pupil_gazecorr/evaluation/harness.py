"""Evaluation on the paper's protocol: every method on every wearer's split, metrics per method.

Every method sees a wearer's calibration fixations and predicts the targets of that
wearer's test fixations (:mod:`.split`); errors (paper Eq. 7) are computed on the test
set only (:mod:`.metrics`). Methods come from :mod:`.registry`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from ..core.dataset import FIXATIONS_FILE, Dataset, data_label, has_truth, read_dataset, read_truth
from ..core.errors import GazeCorrError
from ..core.geometry import angular_error_deg
from .metrics import summarise, uncertainty_stats
from .registry import METHODS, EvalContext, MethodUnavailable, call_method, discover_methods
from .split import calibration_mask, describe_split


def evaluate(test_data: Dataset, methods: Sequence[str] | None = None,
             context: EvalContext | None = None, progress: bool = False) -> dict:
    """Run methods on a dataset with the paper's split; returns the JSON-ready result.

    Keys: ``methods.<name>`` (``mean_deg``, ``sd_deg``, ``per_distance``, ``per_wearer``,
    ``per_group``, ``wearer_means``) or ``skipped.<name>`` (the reason); ``n_fixations``
    (test fixations evaluated), ``split``, ``data``.
    """
    discover_methods()
    context = context or EvalContext()
    names = list(methods) if methods else list(METHODS)
    unknown = [m for m in names if m not in METHODS]
    if unknown:
        raise GazeCorrError(f"unknown method(s) {', '.join(unknown)}; known: {', '.join(METHODS)}")
    fx = test_data.fixations
    mask = calibration_mask(fx)
    if mask.all():   # every fixation calibrates: a table of 'nan ± nan' would say nothing
        where = f"{test_data.path}: " if test_data.path else ""
        raise GazeCorrError(f"{where}0 test fixations: all {len(fx)} fixations are calibration "
                            "targets (3 × 3 per distance), so nothing is left to evaluate on")
    target = test_data.subset(~mask).target_angular()
    test_rows = fx.loc[~mask].reset_index(drop=True)
    per_wearer = [(w, test_data.subset(np.asarray(fx["wearer"] == w) & mask),
                   test_data.subset(np.asarray(fx["wearer"] == w) & ~mask))
                  for w in pd.unique(fx["wearer"])]
    pos = {w: np.flatnonzero(test_rows["wearer"].to_numpy() == w) for w, _, _ in per_wearer}
    result: dict = {"methods": {}, "skipped": {}, "split": describe_split(fx, mask),
                    "n_fixations": int((~mask).sum()),
                    "data": data_label(test_data.meta, context.truth is not None),
                    "dataset": str(test_data.path) if test_data.path else None,
                    "protocol": test_data.meta.get("protocol")}
    bar = tqdm(total=len(names) * len(per_wearer), desc="evaluate", unit="wearer",
               disable=not progress)
    for name in names:
        pred = np.full((len(test_rows), 3), np.nan)
        stated = False
        done = 0
        try:
            for w, calib, test in per_wearer:
                if len(test):
                    got = call_method(METHODS[name].fn, calib, test, context)
                    pred[pos[w], :got.shape[1]] = got
                    stated |= got.shape[1] >= 3
                done += 1
                bar.update()
        except MethodUnavailable as exc:
            result["skipped"][name] = str(exc)
            bar.update(len(per_wearer) - done)
            continue
        except GazeCorrError as exc:   # e.g. a wrong shape: say which method
            bar.close()
            raise GazeCorrError(f"method {name!r}: {exc}") from exc
        err = angular_error_deg(pred[:, :2], target)
        if not np.isfinite(err).any():   # it ran, and predicted nothing usable
            result["skipped"][name] = (f"no finite prediction for any of the {len(err)} test "
                                       "fixations")
            continue
        result["methods"][name] = summarise(err, test_rows)
        result["methods"][name]["description"] = METHODS[name].description
        if stated:
            result["methods"][name]["uncertainty"] = uncertainty_stats(err, pred[:, 2], test_rows)
    bar.close()
    return result


def resolve_datasets(path: str | Path, train: str | Path | None = None
                     ) -> tuple[Dataset, Dataset | None, dict | None]:
    """The test dataset, the training dataset and the truth from a folder.

    ``path`` is a folder holding ``desk/`` (test) and optionally ``robot/`` (the training
    wearer's data), as ``gazecorr simulate --protocol paper`` writes them, or a dataset
    folder: then a dataset ``robot/`` beside it (one holding ``fixations.csv``) is the
    training dataset (``DIR/desk`` finds ``DIR/robot``). ``train`` overrides the training
    dataset.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such folder")
    test_dir = p / "desk" if (p / "desk").is_dir() and not (p / FIXATIONS_FILE).exists() else p
    test = read_dataset(test_dir)
    sibling = test_dir.parent / "robot"
    if train:
        train_dir: Path | None = Path(train)
    elif (p / "robot").is_dir():
        train_dir = p / "robot"
    elif (sibling / FIXATIONS_FILE).is_file() and sibling.resolve() != test_dir.resolve():
        train_dir = sibling
    else:
        train_dir = None
    train_ds = read_dataset(train_dir) if train_dir else None
    truth = read_truth(test_dir) if has_truth(test_dir) else None
    return test, train_ds, truth
