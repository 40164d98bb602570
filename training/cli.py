"""``gazecorr-train``: datasets → trained, exported, carded CorNN/CalNN models.

Subcommands::

    gazecorr-train train DATASET --out DIR [--test DESK] [--preset cpu] [--run RUN] [--resume]
    gazecorr-train bundle --out DIR [--preset cpu]   # a bundle on simulated Wearer 0
    gazecorr-train bundle --install [--preset cpu]   # ... written over the bundled models
    gazecorr-train evaluate DIR [--models DIR] [--train ROBOT]
    gazecorr-train physics ROBOT --out DIR       # the grey-box pair, exported to ONNX
    gazecorr-train ablate [--scale small|medium|paper] [--stage cornn|wearer]
                                                 # the paper's Tables 1 and 2
    gazecorr-train prior [--glasses G] [--walking CSV | --spread-report JSON | --eye-sd X,Y,Z]
                         [--from PRIOR] [--learned MODEL] [--out PATH]
                                                 # the cohort prior + the uncertainty's calibration
    gazecorr-train wearer-net [--glasses G] [--walking CSV | …] [--grid desk|near]
                              [--effect NAME=V,…] [--out DIR]  # the learned stage
    gazecorr-train presets                       # list the presets and where they live
    gazecorr-train upgrade-contract MODEL --out OUT [--glasses G] [--verify-seed N] [--force]
                                                 # a v1 file's metadata → contract v2

The collector (``training/collector/cli.py``) adds ``collect``/``plan``/``handeye`` when
it is installed. Errors in input files print as one line and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import shlex
import sys
from pathlib import Path

from pupil_gazecorr.core.errors import FormatError, GazeCorrError
from pupil_gazecorr.core.lock import folder_lock
from pupil_gazecorr.core.validate import (
    check_not_input,
    check_output_dir,
    check_output_file,
    finite_option,
    int_option,
)
from pupil_gazecorr.models import BUNDLED_DIR as BUNDLE_DIR

BUNDLE_COMMAND = "gazecorr-train bundle --preset cpu --seed 0 --install"

# MKL picks fewer threads than asked when the machine is busy ("dynamic"), and a GEMM
# split another way rounds another way: two trainings with one seed then differ in the
# last bits. Fixed threads make a run reproducible (before torch is imported).
os.environ.setdefault("MKL_DYNAMIC", "FALSE")


def source_checkout() -> Path | None:
    """The repository root when running from a source checkout (editable install), else None.

    Only there may ``bundle`` write into the package's bundled models: from an installed
    wheel that folder is inside site-packages.
    """
    root = Path(__file__).resolve().parents[1]
    inside = BUNDLE_DIR.resolve().is_relative_to(root)
    return root if inside and (root / "pyproject.toml").is_file() and (root / ".git").exists() \
        else None


def bundle_out(out: Path | None, glasses: str, install: bool = False) -> Path:
    """Where ``bundle`` writes: ``--out``, or — with ``install`` (``--install``) only — the
    bundled models of a source checkout (Pupil Invisible's in ``models/assets``, another
    device's in ``models/assets/<name>``). Never by default: the shipped models are
    replaced only when asked by name."""
    if out is not None and install:
        raise FormatError("--out and --install exclude each other "
                          "(--install writes the package's bundled models)")
    if out is not None:
        return Path(out)
    if not install:
        raise FormatError("--out DIR is required (or --install, to "
                          f"replace the package's bundled models in {BUNDLE_DIR})")
    if source_checkout() is None:
        raise GazeCorrError("--install: only in a source checkout (the "
                            f"bundled models in {BUNDLE_DIR} belong to the installed package); "
                            "pass --out DIR")
    return BUNDLE_DIR if glasses == "invisible" else BUNDLE_DIR / glasses


def _common_train(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="cpu",
                   help="preset name (training/presets/*.json) or a JSON file (default cpu)")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    p.add_argument("--run", type=Path, default=None,
                   help="run folder (config, checkpoints, metrics, logs); default runs/<name>")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run in --run from its last checkpoint")
    p.add_argument("--epochs", type=int_option(1, 1_000_000), default=None,
                   help="override the preset's epochs")
    p.add_argument("--max-minutes", type=finite_option(0.0, 100_000.0), default=None,
                   help="override the preset's time limit per network (minutes)")
    p.add_argument("--seed", type=int_option(0, 2**32 - 1), default=None,
                   help="override the preset's seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _config(args):
    from .config import load_config

    return load_config(args.preset, epochs=args.epochs, max_minutes=args.max_minutes,
                       seed=args.seed)


def _threads(cfg) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", str(cfg.threads))


def cmd_train(args) -> int:
    from pupil_gazecorr.core.dataset import read_dataset

    from .pipeline import run_pipeline
    from .simdata import load_with_truth

    cfg = _config(args)
    _threads(cfg)
    run = args.run or Path("runs") / f"{cfg.name}-{Path(args.dataset).resolve().name}"
    # Everything that can fail is checked before the first epoch, and before the run folder
    # exists: a bad --out must not cost a training, nor leave a half run behind.
    check_output_dir(args.out, "--out")
    check_output_dir(run, "--run")
    ds = read_dataset(args.dataset)
    check_training_data(ds, cfg, str(args.dataset))
    test = load_with_truth(args.test) if args.test else None
    run_pipeline(ds, cfg, args.out, run, args.device, args.resume, test,
                 progress=not args.no_progress, command=" ".join(map(shlex.quote, sys.argv)),
                 summary=f"Trained with gazecorr-train on {args.dataset}.")
    return 0


#: Fewer fixations than this cannot train and validate a net (the validation holds whole
#: 150 mm blocks of target locations).
MIN_TRAIN_FIXATIONS = 100


def check_training_data(ds, cfg, where: str) -> None:
    """FormatError unless ``ds`` can be trained on: enough fixations, and a split by
    location that leaves fixations on both sides."""
    from .preprocess import split_by_location

    if len(ds) < MIN_TRAIN_FIXATIONS:
        raise FormatError(f"{where}: {len(ds)} fixations; training needs at least "
                          f"{MIN_TRAIN_FIXATIONS} (a robot grid has about 10,000)")
    val = split_by_location(ds.targets_mm(), cfg.val_fraction, cfg.val_block_mm, cfg.seed)
    if not val.any() or val.all():
        raise FormatError(f"{where}: the split by location ({cfg.val_block_mm:g} mm blocks, "
                          f"val_fraction {cfg.val_fraction:g}) leaves "
                          f"{'no validation' if not val.any() else 'no training'} fixations: "
                          "the targets cover too few places")


def _bundle_command() -> str:
    ran = "gazecorr-train " + " ".join(map(shlex.quote, sys.argv[1:]))
    return BUNDLE_COMMAND if ran.strip() == BUNDLE_COMMAND else f"{BUNDLE_COMMAND} (this run: {ran})"


def cmd_bundle(args) -> int:
    from . import pipeline  # noqa: F401  (torch: a missing extra fails now, not after the simulation)
    from .simdata import desk_dataset, robot_dataset

    cfg = _config(args)
    _threads(cfg)
    seed = 0 if args.seed is None else args.seed
    glasses = args.glasses
    run = args.run or Path("runs") / (f"bundle-{cfg.name}" if glasses == "invisible"
                                      else f"bundle-{cfg.name}-{glasses}")
    # Where it writes is settled before the simulation: never the shipped models unasked.
    out = bundle_out(args.out, glasses, args.install)
    check_output_dir(out, "--out")
    check_output_dir(run, "--run")
    robot, _ = robot_dataset(seed, glasses=glasses)
    test = desk_dataset(seed, glasses=glasses)
    with folder_lock((run, "--run"), (out, "--out")):   # the physics pair is written first
        return _bundle(args, cfg, seed, glasses, robot, test, run, out)


def _bundle(args, cfg, seed: int, glasses: str, robot, test, run: Path, out: Path) -> int:
    from pupil_gazecorr.core.device import CITATION, device_spec

    from . import protocol
    from .physics_export import export_physics_pair
    from .pipeline import run_pipeline

    spec = device_spec(glasses)
    summary = ("Bundled default model of pupil-gazecorr. TRAINED ON SIMULATED DATA ONLY: "
               "the simulated Wearer-0 robot grid (pupil_gazecorr.sim.protocols.robot_grid, "
               f"seed {seed}, 10,405 fixations), not on a real robot or a real wearer. "
               f"Device: {glasses}, with its measured geometry from core.device (eye "
               f"{list(spec.eye_mm)} mm, Z0 {spec.z0_mm:g} mm, near depth {spec.near_mm:g} mm), "
               f"fitted to the walking-task parallax aggregates of {CITATION}. "
               "Evaluated on the simulated 20-wearer desk grid with the same geometry. Replace "
               "it with a model trained on your own robot data (gazecorr-train train) for real "
               "use.")
    # The physics pair first: it has no training to wait for, and the nets' card then
    # carries its numbers beside theirs.
    phys = export_physics_pair(robot, out / "physics")
    print(f"physics pair → {out / 'physics'}: E = "
          f"{[round(v, 1) for v in phys['geometry']['eye_mm']]} mm")
    extra = dict(protocol.EVALUATION_METHODS)
    if out != BUNDLE_DIR:
        extra["physics_contract"] = protocol.onnx_pair(out / "physics" / "cornn.onnx",
                                                       out / "physics" / "calnn.onnx").method
    run_pipeline(robot, cfg, out, run, args.device, args.resume, test,
                 progress=not args.no_progress, summary=summary, extra_methods=extra,
                 command=_bundle_command())
    return 0


def cmd_evaluate(args) -> int:
    from pupil_gazecorr.evaluation import resolve_datasets

    from . import protocol

    if args.json:                     # before the evaluation, not after it
        check_output_file(args.json, "--json")
    test, train, truth = resolve_datasets(args.test, args.train)
    models = args.models or BUNDLE_DIR
    if args.json:                     # and never over what it reads
        from pupil_gazecorr.core.dataset import dataset_files

        check_not_input(args.json, [*dataset_files(test.path),
                                    *dataset_files(train.path if train else None),
                                    *(Path(models) / f"{k}.onnx" for k in ("cornn", "calnn"))],
                        "--json")
    methods = {"cornn": protocol.onnx_pair(models / "cornn.onnx", models / "calnn.onnx").method,
               **protocol.EVALUATION_METHODS}
    report = protocol.evaluate(test, methods, train=train, truth=truth)
    if not report["methods"]:   # "no method ran" is no evaluation
        why = "; ".join(f"{k}: {v}" for k, v in report.get("skipped", {}).items())
        raise GazeCorrError(f"no method could be evaluated ({why or 'none chosen'})")
    print(protocol.format_report(report))
    if args.json:
        from .runio import write_json_atomic

        write_json_atomic(args.json, report)
    return 0


def cmd_physics(args) -> int:
    from .physics_export import export_physics_pair
    from .simdata import load_with_truth

    check_output_dir(args.out, "--out")
    ds, _ = load_with_truth(args.dataset)
    rec = export_physics_pair(ds, args.out)
    print(f"physics pair: E = {rec['geometry']['eye_mm']} mm, Z0 = {rec['geometry']['z0_mm']:.0f}"
          f" mm; written to {args.out}")
    return 0


def cmd_ablate(args) -> int:
    from .ablate import run_ablations, run_wearer_ablations

    check_output_dir(args.out, "--out")
    if args.stage == "cornn":
        run_ablations(scale=args.scale, device=args.device, out=args.out, only=args.only,
                      progress=not args.no_progress)
        return 0
    from pupil_gazecorr.correction.prior import bundled_prior

    from .cohorts import measured_spec

    spec = measured_spec(_spread(args), args.glasses, name=f"{args.glasses}-{args.grid}")
    run_wearer_ablations(spec, bundled_prior(args.glasses), scale=args.scale, out=args.out,
                         grid=args.grid, only=args.only, device=args.device,
                         progress=not args.no_progress, seeds=args.seeds,
                         command=" ".join(map(shlex.quote, ["gazecorr-train", *sys.argv[1:]])))
    return 0


def _spread(args) -> dict:
    """The measured eye spread the cohort is drawn with: the registry's
    (``DeviceSpec.wearer_eye_sd_mm``), or one of the three options."""
    from .cohorts import measured_spread, registry_spread, spread_from_report

    given = [a for a in ("walking", "spread_report", "eye_sd") if getattr(args, a) is not None]
    if len(given) > 1:
        raise GazeCorrError("say where the wearers' spread comes from: at most one of --walking "
                            "CSV (a walking-form table), --spread-report JSON (a diagnose "
                            "report's devices.<glasses>.spread) or --eye-sd X,Y,Z (mm); none: "
                            "the registry's")
    if not given:
        return registry_spread(args.glasses)
    if args.walking is not None:
        return measured_spread(args.walking, args.glasses)
    if args.spread_report is not None:
        return spread_from_report(args.spread_report, args.glasses)
    x, y, _ = args.eye_sd
    return {"eye_x_mm_sd": x, "eye_y_mm_sd": y, "source": f"--eye-sd {args.eye_sd}"}


def _prior_out(out: Path | None, glasses: str) -> Path:
    from pupil_gazecorr.correction.prior import PRIOR_FILE

    return Path(out) if out is not None else bundle_out(None, glasses) / PRIOR_FILE


def cmd_prior(args) -> int:
    from pupil_gazecorr.correction.prior import load_prior, save_prior

    from .cohorts import measured_spec
    from .prior import calibrate_uncertainty, calibration_cohorts, learn_prior

    out = _prior_out(args.out, args.glasses)
    check_output_file(out, "--out")
    spec = measured_spec(_spread(args), args.glasses)
    if args.eye_sd is not None:
        spec = spec.replace(eye_sd_mm=tuple(args.eye_sd))
    learned = None
    if args.learned is not None:
        from pupil_gazecorr.models import contract as mc
        from pupil_gazecorr.models.loading import OnnxModel

        learned = OnnxModel(args.learned, kind=mc.KIND_WEARER)
    prior = load_prior(args.from_prior) if args.from_prior else learn_prior(spec, args.wearers)
    if not args.no_calibrate:
        prior = calibrate_uncertainty(prior, calibration_cohorts(spec, args.calibration_wearers),
                                      learned)
    prov = dict(prior.provenance)
    if args.from_prior is not None and "command" in prov:   # the command that learned it
        prov.setdefault("learned_by_command", prov.pop("command"))
    prov["command"] = " ".join(map(shlex.quote, ["gazecorr-train", *sys.argv[1:]]))
    from dataclasses import replace
    save_prior(replace(prior, provenance=prov), out)
    print(f"prior → {out}")
    return 0


def cmd_wearer_net(args) -> int:
    from pupil_gazecorr.correction.prior import bundled_prior, load_prior
    from pupil_gazecorr.sim.effects import parse_effect

    from .cohorts import measured_spec
    from .wearer_net import train_wearer_net

    out = Path(args.out) if args.out is not None else bundle_out(None, args.glasses)
    check_output_dir(out, "--out")
    cfg = _config(args)
    _threads(cfg)
    effects = dict(parse_effect(e) for e in args.effect)
    name = args.name or ("-".join([args.glasses, args.grid, *sorted(effects)]))
    spec = measured_spec(_spread(args), args.glasses, name=name,
                         effects={k: v.tolist() for k, v in effects.items()})
    prior = load_prior(args.prior) if args.prior else bundled_prior(args.glasses)
    run = args.run or Path("runs") / f"wearer-net-{name}"
    check_output_dir(run, "--run")
    train_wearer_net(spec, prior, cfg, out, run, n_wearers=args.wearers,
                     n_test_wearers=args.test_wearers, device=args.device,
                     progress=not args.no_progress, grid=args.grid,
                     command=" ".join(map(shlex.quote, ["gazecorr-train", *sys.argv[1:]])))
    return 0


def _spread_options(p: argparse.ArgumentParser) -> None:
    from pupil_gazecorr.core.validate import finite_option as fo

    p.add_argument("--glasses", default="invisible", choices=("invisible", "neon"),
                   help="the glasses (core.device); the spreads are that device's")
    p.add_argument("--walking", type=Path, default=None,
                   help="a walking-form table: the eye spread from its quartiles, by diagnose's "
                        "table fit (default: the registry's DeviceSpec.wearer_eye_sd_mm, which "
                        "is that fit of parallax-walking/offset_vs_distance.csv)")
    p.add_argument("--spread-report", type=Path, default=None,
                   help="a gazecorr diagnose report with devices.<glasses>.spread")

    def three(text: str) -> tuple[float, float, float]:
        parts = [fo(0.01, 100.0)(v) for v in text.split(",")]
        if len(parts) != 3:
            raise argparse.ArgumentTypeError("needs three numbers X,Y,Z (mm)")
        return parts[0], parts[1], parts[2]

    p.add_argument("--eye-sd", type=three, default=None, help="eye spread X,Y,Z (mm) as given")


def cmd_presets(args) -> int:
    from .config import PRESETS, load_config, preset_names

    for name in preset_names():
        cfg = load_config(name)
        print(f"{name:<8} {cfg.layers} x {cfg.units}, {cfg.epochs} epochs, batch {cfg.batch_size}"
              f"  ({PRESETS / (name + '.json')})")
    return 0


def _upgrade_command(args) -> str:
    words = ["gazecorr-train", "upgrade-contract", str(args.model), "--out", str(args.out)]
    for flag, value in (("--glasses", args.glasses), ("--kind", args.kind),
                        ("--verify-seed", args.verify_seed)):
        if value is not None:
            words += [flag, str(value)]
    return " ".join(map(shlex.quote, words + (["--force"] if args.force else [])))


def cmd_upgrade_contract(args) -> int:
    from .upgrade import upgrade_contract

    check_output_file(args.out, "--out")
    rec = upgrade_contract(args.model, args.out, glasses=args.glasses, kind=args.kind,
                           force=args.force, verify_seed=args.verify_seed,
                           command=_upgrade_command(args))
    g = rec["geometry"]
    print(f"{args.model} → {args.out}: contract {rec['from_contract']} → 2, geometry {g['device']} "
          f"(eye {g['eye_mm']} mm, Z0 {g['z0_mm']:g} mm, near {g['near_mm']:g} mm; from "
          f"{rec['device_from']}); sha256 {rec['from_sha256'][:12]}… → {rec['sha256'][:12]}…, "
          f"weights {rec['weights_sha256'][:12]}… unchanged"
          + (f"; card {rec['card']}" if rec["card"] else ""))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gazecorr-train",
        description="datasets → trained, exported, carded CorNN/CalNN models (and the robot "
                    "collector's commands)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("train", help="train, evaluate, export and card both nets on a dataset")
    p.add_argument("dataset", type=Path, help="dataset folder (fixations.csv + meta.json)")
    p.add_argument("--out", type=Path, required=True, help="where the .onnx files and cards go")
    p.add_argument("--test", type=Path, default=None,
                   help="a desk-grid dataset folder to evaluate the pair on (paper protocol)")
    _common_train(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("bundle", help="the bundled default models (simulated Wearer-0 robot grid)")
    p.add_argument("--glasses", default="invisible", choices=("invisible", "neon"),
                   help="whose measured geometry to simulate (core.device); --device is the "
                        "torch device (default invisible; neon writes models/assets/neon)")
    p.add_argument("--out", type=Path, default=None,
                   help="where the pair, its physics pair and cards go (required unless "
                        "--install)")
    p.add_argument("--install", action="store_true",
                   help="replace the package's bundled models (models/assets; a source "
                        "checkout only): the shipped files are written only when asked")
    _common_train(p)
    p.set_defaults(func=cmd_bundle)

    p = sub.add_parser("evaluate", help="a pair and the physics corrector on the paper protocol")
    p.add_argument("test", type=Path, help="desk-grid dataset, or a folder with desk/ and robot/")
    p.add_argument("--train", type=Path, default=None,
                   help="the training wearer's dataset (default: TEST/robot)")
    p.add_argument("--models", type=Path, default=None,
                   help="folder with cornn.onnx and calnn.onnx (default: the bundled pair)")
    p.add_argument("--json", type=Path, default=None, help="write the report here")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("physics", help="fit the grey-box corrector and export it as ONNX")
    p.add_argument("dataset", type=Path, help="robot-grid dataset folder")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=cmd_physics)

    p = sub.add_parser("ablate", help="the paper's ablations (Tables 1 and 2), of CorNN or of "
                                      "the learned stage")
    p.add_argument("--stage", choices=("cornn", "wearer"), default="cornn",
                   help="cornn: the paper's CorNN on the robot grid; wearer: the learned stage "
                        "on many simulated wearers (needs the spread options)")
    _spread_options(p)
    p.add_argument("--grid", choices=("desk", "near"), default="near",
                   help="--stage wearer: the wearers' targets (default near: 15–50 cm)")
    p.add_argument("--scale", choices=("small", "medium", "paper"), default="small",
                   help="small: CPU-affordable (stated in the output); medium: 17x its "
                        "training; paper: full scale (GPU)")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    p.add_argument("--out", type=Path, default=Path("runs") / "ablate")
    p.add_argument("--only", nargs="*", default=None, help="run only these rows")
    p.add_argument("--seeds", type=int_option(1, 20), default=1,
                   help="--stage wearer: train every row with this many seeds and give each "
                        "change an SE from their spread (default 1)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_ablate)

    p = sub.add_parser("prior", help="the cohort prior (empirical Bayes on simulated wearers "
                                     "with measured spreads) and the uncertainty's calibration")
    _spread_options(p)
    p.add_argument("--out", type=Path, default=None,
                   help="default: the glasses' bundled prior.json (a source checkout only)")
    p.add_argument("--from", dest="from_prior", type=Path, default=None,
                   help="start from this prior file (recalibrate only)")
    p.add_argument("--learned", type=Path, default=None,
                   help="a learned stage (cornn_wearer) to calibrate the uncertainty of too")
    p.add_argument("--wearers", type=int_option(10, 10_000), default=60,
                   help="training wearers for the prior (default 60)")
    p.add_argument("--calibration-wearers", type=int_option(5, 10_000), default=40,
                   help="held-out wearers of the measured cohort for the uncertainty's "
                        "calibration (beside 40 of the default cohort's kind; default 40)")
    p.add_argument("--no-calibrate", action="store_true", help="the prior alone")
    p.set_defaults(func=cmd_prior)

    p = sub.add_parser("wearer-net", help="the learned stage: a CorNN on many wearers, a "
                                          "residual on physics, conditioned on the wearer")
    _spread_options(p)
    p.add_argument("--out", type=Path, default=None,
                   help="where cornn_wearer.onnx and its card go (default: the glasses' bundled "
                        "models, a source checkout only)")
    p.add_argument("--prior", type=Path, default=None, help="the prior (default: bundled)")
    p.add_argument("--grid", choices=("desk", "near"), default="desk",
                   help="the wearers' targets: the desk grid (50–130 cm) or the near grid "
                        "(15–50 cm)")
    p.add_argument("--effect", action="append", default=[], metavar="NAME=V,…",
                   help="an effect every wearer's device shares (sim.effects), e.g. "
                        "intrinsics=25,-20,0.03 (repeatable)")
    p.add_argument("--name", default=None, help="the cohort's name (default from the options)")
    p.add_argument("--wearers", type=int_option(5, 10_000), default=100)
    p.add_argument("--test-wearers", type=int_option(3, 10_000), default=20)
    _common_train(p)
    p.set_defaults(func=cmd_wearer_net, preset="wearer")

    p = sub.add_parser("presets", help="list the presets")
    p.set_defaults(func=cmd_presets)

    p = sub.add_parser("upgrade-contract",
                       help="rewrite a contract-v1 model's metadata to v2 (graph and weights "
                            "untouched; its card beside it too)")
    p.add_argument("model", type=Path, help="the .onnx file (contract v1)")
    p.add_argument("--out", type=Path, required=True,
                   help="where the v2 file goes (may be MODEL itself); its card goes beside it")
    p.add_argument("--glasses", default=None, choices=("invisible", "neon"),
                   help="the device when trained_on names none (refused if it names another)")
    p.add_argument("--kind", default=None, choices=("cornn", "calnn"),
                   help="refuse a model of the other kind")
    p.add_argument("--verify-seed", type=int_option(0, 2**32 - 1), default=None,
                   help="re-simulate the robot grid with this seed and refuse unless it is the "
                        "training data (models from `gazecorr-train bundle --seed N`)")
    p.add_argument("--force", action="store_true", help="rewrite a model already at v2")
    p.set_defaults(func=cmd_upgrade_contract)

    # The collector engineer's subcommands, when that module exists.
    try:
        collector = importlib.import_module("training.collector.cli")
    except ImportError:
        collector = None
    except Exception as exc:  # a broken collector must not take training down with it
        print(f"gazecorr-train: note: collector commands unavailable ({exc})", file=sys.stderr)
        collector = None
    if collector is not None and hasattr(collector, "register"):
        collector.register(sub)
    return parser


#: What the training extra installs (pyproject.toml), by the name it is imported as: a
#: command that needs one of them says how to install it, in one line.
TRAINING_EXTRA = {name: ".[training]" for name in ("torch", "onnx", "rtde_control",
                                                   "rtde_receive", "rtde_io")}


def main(argv: list[str] | None = None) -> int:
    from pupil_gazecorr.cli import run_subcommand

    argv = sys.argv[1:] if argv is None else list(argv)
    return run_subcommand(build_parser(), argv, interrupted="interrupted (resume with --resume)",
                          extras=TRAINING_EXTRA)


if __name__ == "__main__":
    sys.exit(main())
