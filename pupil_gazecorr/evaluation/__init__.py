"""Evaluation on the paper's protocol (``gazecorr evaluate``).

In data-flow order: :mod:`.split` (calibration and test fixations per wearer),
:mod:`.registry` (the methods and how they are found), :mod:`.harness` (every method on
every wearer), :mod:`.metrics` (paper Eq. 7 per distance, wearer and group),
:mod:`.report` (tables and figures), :mod:`.cli`. The evaluation's own methods are in
:mod:`.methods`.
"""

from .harness import evaluate, resolve_datasets
from .metrics import summarise
from .registry import (
    ENTRY_POINT_GROUP,
    METHODS,
    EvalContext,
    MethodInfo,
    MethodUnavailable,
    discover_methods,
    load_method,
    register_method,
)
from .report import format_table, write_figures
from .split import CALIB_COLUMNS, CALIB_ROWS, calibration_mask, describe_split

__all__ = [
    "CALIB_COLUMNS", "CALIB_ROWS", "ENTRY_POINT_GROUP", "METHODS", "EvalContext", "MethodInfo",
    "MethodUnavailable", "calibration_mask", "describe_split", "discover_methods", "evaluate",
    "format_table", "load_method", "register_method", "resolve_datasets", "summarise",
    "write_figures",
]
