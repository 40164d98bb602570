"""``gazecorr evaluate``: accuracy per method, wearer and distance, with figures."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable

from ..core.atomic import write_tied
from ..core.dataset import dataset_files
from ..core.errors import GazeCorrError
from ..core.validate import check_not_input, check_output_dir, check_output_file
from ..sim.truth import check_truth
from .harness import evaluate, resolve_datasets
from .registry import METHODS, EvalContext, discover_methods, load_method, register_method
from .report import format_table, write_figures


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", help="dataset folder, or a folder with desk/ (and robot/)")
    parser.add_argument("--json", dest="json_out", help="write the full result as JSON here")
    parser.add_argument("--figures", help="write PNG figures into this folder")
    parser.add_argument("--methods", help="comma-separated methods to run (default: all)")
    parser.add_argument("--method", action="append", default=[], metavar="NAME=MODULE:FUNCTION",
                        help="add a method fn(calib, test[, context]) -> (n, 2) angles (repeatable)")
    parser.add_argument("--train", help="the training wearer's dataset (default: DIR/robot)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Outputs first: a bad --json or --figures fails before the evaluation, not after it.
    if args.json_out:
        check_output_file(args.json_out, "--json")
    if args.figures:
        check_output_dir(args.figures, "--figures")
    notes = discover_methods()
    # --method adds to this run only: a later run in the same process (a notebook, a test
    # calling main() again) must not find, and evaluate by default, another run's methods
    before = dict(METHODS)
    try:
        for spec in args.method:
            name, fn = load_method(spec)
            register_method(name, fn)
        return _run(args, notes)
    finally:
        METHODS.clear()
        METHODS.update(before)


def _run(args: argparse.Namespace, notes: list[str]) -> int:
    test, train, truth = resolve_datasets(args.dir, args.train)
    # A report must never land on its own data (--json DS/desk/fixations.csv).
    inputs = [*dataset_files(test.path), *dataset_files(train.path if train else None)]
    if args.json_out:
        check_not_input(args.json_out, inputs, "--json")
    if args.figures:
        check_not_input(args.figures, inputs, "--figures")
    if truth is not None:   # the oracle inverts it: a corrupt truth is bad input, not a bug
        check_truth(truth, str(test.path / "truth.json") if test.path else "truth.json")
    names = [m.strip() for m in args.methods.split(",")] if args.methods else None
    result = evaluate(test, names, EvalContext(train, truth), progress=not args.no_progress)
    if not result["methods"]:   # every method skipped: nothing was evaluated
        why = "; ".join(f"{k}: {v}" for k, v in result["skipped"].items())
        raise GazeCorrError(f"no method could be evaluated ({why or 'none chosen'})")
    result["notes"] = notes
    # which folder the training wearer came from (it may be found beside DIR, not named)
    result["train"] = str(train.path) if train is not None and train.path else None
    print(format_table(result))
    if result["train"]:
        print(f"training wearer (baseline, corpara): {result['train']}", file=sys.stderr)
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
    figures: list = []
    if args.json_out or args.figures:
        # The JSON names the figures it belongs to by hash, and is written after them.
        figures = list(write_tied(args.json_out, result, lambda: (
            write_figures(result, args.figures) if args.figures else []), key="figures")
            ["figures"])
    for p in figures:
        print(f"figure: {p}")
    return 0


def main(argv: Iterable[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="gazecorr evaluate")
    configure_parser(parser)
    return run(parser.parse_args(list(argv) if argv is not None else None))
