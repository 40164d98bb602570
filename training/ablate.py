"""``gazecorr-train ablate``: the paper's Tables 1 and 2 on the simulated protocol.

Each row retrains CorNN with one change against the reference configuration (a second
seed of the reference shows the spread that training noise alone gives), on the
simulated Wearer-0 robot grid, and measures the mean angular error (paper Eq. 7) on the
simulated 20-wearer desk grid, with every wearer's offset from the *reference* CalNN
(paper Eq. 6 on the calibration subset of :mod:`pupil_gazecorr.evaluation`), so a row's
change is CorNN's alone. Rows are % change in mean error against the reference.

``--scale small`` (the default, CPU-affordable, ~15 min on 2 cores): units ÷ 5, batch
2048, 5 epochs of 60,000 samples drawn from the 201-fold augmented set (no time limit,
so every row gets the same training), no dropout (at this budget dropout 0.1 doubles the
error); ``--scale medium``: the same nets with 17 × the training (25 epochs of 200,000);
``--scale paper``: the ``paper`` preset as it is (20 × 500, batch 100,000, 3000 epochs: a
GPU job).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pupil_gazecorr.core.errors import ModelError

from .config import TrainConfig, load_config
from .runio import write_json_atomic

#: The paper's figures (% change of mean error vs its reference). Their values are not in
#: this workspace (fill them in from the paper to print them beside ours); what is known
#: (as recorded when the ablations were specified) is their sign: in the paper every change
#: made the error worse.
PAPER_PERCENT: dict[str, float | None] = {
    "MAE loss": None, "Cartesian representation": None, "no residual": None,
    "no augmentation": None, "20 x 300": None, "20 x 100": None, "10 x 500": None,
    "10 x 300": None, "10 x 100": None,
}


#: The reference row's name (its net is the paper's 20 × 500 only at ``--scale paper``).
REFERENCE = "reference"


def net_label(layers: int, units: int) -> str:
    """A net's size as the rows name it: ``"20 x 100"``."""
    return f"{layers} x {units}"


def rows(ref: TrainConfig, scale: str) -> dict[str, tuple[str, TrainConfig]]:
    """Row name → (table, config).

    Names are the paper's rows (``"20 x 300"`` is the paper's 20 × 300 net); below paper
    scale the net actually trained is smaller (units ÷ 5): each result row says which
    (``net``, beside ``paper_net``).
    """
    div = 1 if scale == "paper" else 5
    out = {REFERENCE: ("both", ref),
           "reference, seed 1": ("spread", ref.replace(seed=1)),
           "MAE loss": ("1", ref.replace(loss="mae")),
           "Cartesian representation": ("1", ref.replace(representation="cartesian")),
           "no residual": ("1", ref.replace(residual=False)),
           "no augmentation": ("1", ref.replace(augment_count=0))}
    for layers in (20, 10):
        for units in (500, 300, 100):
            if (layers, units) == (20, 500):
                continue
            out[f"{layers} x {units}"] = ("2", ref.replace(layers=layers, units=max(units // div, 4)))
    return out


def reference_config(scale: str) -> TrainConfig:
    """The reference row's configuration at ``scale`` (small | medium | paper)."""
    paper = load_config("paper")
    if scale == "paper":
        return paper
    if scale == "medium":
        # The small scale's nets with 17 × its training budget: does a sign move with budget?
        return reference_config("small").replace(name="ablate-medium", epochs=25,
                                                 samples_per_epoch=200_000, patience=25)
    # A fixed number of epochs, no time limit: a row must not win because the shared
    # machine happened to be idle while it trained.
    return paper.replace(name="ablate-small", units=paper.units // 5, batch_size=2048, epochs=5,
                         samples_per_epoch=60_000, dropout=0.0, lr=1e-3, patience=5,
                         validate_every=1, max_minutes=0.0)


def run_ablations(scale: str = "small", device: str = "cpu", out: str | Path = "runs/ablate",
                  only: list[str] | None = None, progress: bool = True, seed: int = 0,
                  robot=None, desk=None, reference: TrainConfig | None = None,
                  log=print) -> dict:
    """Train every row (or ``only`` those, with the reference rows), evaluate, print and
    save ``ablation.json``. ``robot``/``desk`` (dataset, and (dataset, truth)) and
    ``reference`` (the reference configuration) default to the paper protocol at ``scale``.
    """
    from . import protocol
    from .pipeline import torch_pair
    from .simdata import desk_dataset, robot_dataset
    from .train import build_data, train_model

    out = Path(out)
    ref = reference or reference_config(scale)
    # the paper's ablations: its protocol on its glasses, Pupil Invisible
    robot = robot or robot_dataset(seed, glasses="invisible")[0]
    desk, truth = desk or desk_dataset(seed, glasses="invisible")
    table = rows(ref, scale)
    if only:
        unknown = [r for r in only if r not in table]
        if unknown:
            raise ValueError(f"unknown row(s) {unknown}; rows: {list(table)}")
    data_cache: dict[tuple, object] = {}

    def data_for(cfg: TrainConfig):
        key = (cfg.augment_count, cfg.seed)
        if key not in data_cache:
            data_cache[key] = build_data(robot, cfg)
        return data_cache[key]

    calnn = train_model(ref, "calnn", data_for(ref), out / "reference-calnn", device,
                        resume=True, progress=progress).model
    results = {}
    for name, (tab, cfg) in table.items():
        if only and name not in only and not name.startswith("reference"):
            continue
        folder = out / name.replace(" ", "_").replace("(", "").replace(")", "")
        cornn = train_model(cfg, "cornn", data_for(cfg), folder, device, resume=True,
                            progress=progress).model
        rep = protocol.evaluate(desk, {"cornn": torch_pair(cornn, calnn).method}, builtins=())
        m = rep["methods"]["cornn"]
        results[name] = {"table": tab, "net": net_label(cfg.layers, cfg.units),
                         "paper_net": _paper_net(name), "mean_deg": m["mean_deg"],
                         "sd_deg": m["sd_deg"], "per_distance": m["per_distance"],
                         "layers": cfg.layers,
                         "units": cfg.units, "loss": cfg.loss,
                         "representation": cfg.representation, "residual": cfg.residual,
                         "augment_count": cfg.augment_count}
        log(f"{name}: mean {m['mean_deg']:.3f}°")
    base = results[REFERENCE]["mean_deg"]
    for r in results.values():
        r["percent_vs_reference"] = 100.0 * (r["mean_deg"] / base - 1.0)
    report = {"scale": scale, "reference": ref.to_dict(), "rows": results,
              "data": ("trained on simulated Wearer-0 robot grid (10,405 fixations); tested on "
                       f"the simulated desk grid, {rep['split']['n_wearers']} wearers, "
                       f"{rep['n_fixations']} test fixations; offsets from the reference CalNN"),
              "paper_percent": PAPER_PERCENT,
              "note": ("small scale: units / 5 (500, 300, 100 -> 100, 60, 20), "
                       "5 epochs of 60k samples, batch 2048, no dropout — a "
                       "CPU-affordable stand-in; "
                       "--scale paper runs the paper's own configuration")
              if scale == "small" else
              "medium scale: the small scale's nets (units / 5), 25 epochs of 200k samples "
              "(17 x the small budget)" if scale == "medium" else "paper scale"}
    write_json_atomic(out / "ablation.json", report)
    log(format_ablation(report))
    return report


def _paper_net(name: str) -> str:
    """The paper's net for a row: its own size for the size rows, else 20 × 500."""
    return name if name[:1].isdigit() else net_label(20, 500)


def label_nets(report: dict) -> dict:
    """Give every row ``net`` (the size trained) and ``paper_net``; returns ``report``.

    Also renames the reference row of reports written before it was scale-neutral
    (``"reference (20 x 500)"``, whatever net was trained) to :data:`REFERENCE`.
    """
    rows_ = report["rows"]
    if "reference (20 x 500)" in rows_:
        report["rows"] = rows_ = {REFERENCE if k == "reference (20 x 500)" else k: v
                                  for k, v in rows_.items()}
    for name, r in rows_.items():
        r.setdefault("net", net_label(r["layers"], r["units"]))
        r.setdefault("paper_net", _paper_net(name))
    return report


def format_ablation(report: dict) -> str:
    label_nets(report)
    stage = f" of the {report['stage']} stage" if report.get("stage") else ""
    lines = [f"Ablations{stage} ({report['scale']} scale): {report['data']}", report["note"], "",
             f"{'row':<28}{'table':>6}{'paper net':>11}{'net used':>10}{'mean°':>8}"
             f"{'% vs ref':>10}{'± SE':>7}{'paper %':>9}"]
    for name, r in report["rows"].items():
        paper = report["paper_percent"].get(name)
        ptxt = (f"{paper:+.1f}" if isinstance(paper, (int, float))
                else "worse" if name in report["paper_percent"] else "")
        se = r.get("percent_se")
        setxt = "" if se is None else f"{se:.1f}{'' if r.get('beyond_seed_noise') else '~'}"
        lines.append(f"{name:<28}{r['table']:>6}{r['paper_net']:>11}{r['net']:>10}"
                     f"{r['mean_deg']:>8.3f}{r['percent_vs_reference']:>+10.1f}{setxt:>7}"
                     f"{ptxt:>9}")
    if report.get("physics_field_mean_deg") is not None:
        lines.append(f"physics + field (no learned stage) on the same held-out wearers: "
                     f"{report['physics_field_mean_deg']:.3f}°")
    lines.append("row: the paper's row; net used: the net trained at this scale (layers x units)")
    spread = report.get("seed_spread")
    if spread:
        lines.append(f"± SE: training noise, from {spread['seeds_per_row']} seeds per row "
                     f"(typical relative SD {100 * spread['typical_relative_sd']:.1f} %, the "
                     f"reference's {100 * spread['reference_relative_sd']:.1f} %); '~': within "
                     "2 SE, not told from reseeding")
    lines.append("paper %: 'worse' = the paper reports a worse error for this change; its "
                 "figure is not recorded in training/ablate.py:PAPER_PERCENT")
    return "\n".join(lines)


# --- the learned stage (gazecorr-train wearer-net) ----------------------------------------
#: The learned stage's own row: the net without the wearer's parameters (they are zeroed).
NO_CONDITIONING = "no wearer conditioning"


def wearer_reference_config(scale: str) -> TrainConfig:
    """The learned stage's reference row at ``scale``: the CorNN reference's net and budget
    (:func:`reference_config`), with the learned stage's augmentation (8 orientations within
    45° per fixation: its samples are many wearers' fixations, not one robot grid's)."""
    return reference_config(scale).replace(name=f"wearer-ablate-{scale}", augment_count=8,
                                           augment_max_deg=45.0)


def run_wearer_ablations(spec, prior, scale: str = "small", out: str | Path = "runs/ablate-wearer",
                         grid: str = "near", n_wearers: int = 60, n_test_wearers: int = 15,
                         only: list[str] | None = None, device: str = "cpu",
                         progress: bool = False, seeds: int = 1,
                         reference: TrainConfig | None = None, command: str = "",
                         log=print) -> dict:
    """The paper's Tables 1 and 2 for the learned stage: each row retrains it with one
    change on the same simulated wearers (``spec`` on ``grid``, fitted once under
    ``prior``), measured on the same held-out wearers (the evaluation's split), beside
    physics + field; plus :data:`NO_CONDITIONING`. Rows are % change in mean error against
    the reference.

    With ``seeds`` ≥ 2 every row is trained that many times (training seeds ``seed``,
    ``seed + 1``, …; the wearers stay the same), its ``mean_deg`` is their mean, and its
    change gets an SE from the seeds' spread (:func:`seed_statistics`): a row whose change
    is within twice it is not told apart from reseeding at this scale. Each (row, seed) is
    written to ``out/<row>/seed_<n>.json`` as it finishes, and a rerun with the same
    configuration reads it back instead of training again (a killed run resumes).
    """
    from .wearer_net import train_wearer_net

    if seeds < 1:
        raise ValueError(f"seeds must be ≥ 1, got {seeds}")
    out = Path(out)
    ref = reference or wearer_reference_config(scale)
    table = rows(ref, scale)
    if seeds > 1:     # every row has its own seeds: the second-seed row would repeat one
        del table["reference, seed 1"]
    table[NO_CONDITIONING] = ("new", ref)
    cache: dict = {}
    results = {}
    base_deg = None
    tested = fixations = None
    for name, (tab, cfg) in table.items():
        if only and name not in only and not name.startswith("reference"):
            continue
        folder = out / name.replace(" ", "_")
        conditioned = name != NO_CONDITIONING
        runs = []
        for k in range(seeds):
            c = cfg.replace(seed=cfg.seed + k)
            done = folder / f"seed_{c.seed}.json"
            # what the result depends on, as read back from the file (lists, not tuples):
            # the cohort's whole spec (its name does not change with its spreads) and the
            # prior its wearers are fitted under
            key = json.loads(json.dumps({
                "config": c.to_dict(), "conditioned": conditioned, "cohort": spec.to_dict(),
                "prior": prior.distribution_sha256, "grid": grid, "n_wearers": n_wearers,
                "n_test_wearers": n_test_wearers}))
            rec = _finished(done, key)
            if rec is None:
                s = train_wearer_net(spec, prior, c, folder, folder, n_wearers=n_wearers,
                                     n_test_wearers=n_test_wearers, device=device,
                                     conditioned=conditioned, progress=progress,
                                     cache=cache, export=False, grid=grid, log=lambda *_: None)
                h = s["evaluation"]["heldout_wearers"]
                if not math.isfinite(h["learned_mean_deg"]):
                    # a number that is not one must not become a row, nor a file a rerun
                    # would read back; the rows and seeds written so far stay for the rerun
                    raise ModelError(
                        f"ablation row {name!r}, seed {c.seed}: the trained net's held-out "
                        f"error is {h['learned_mean_deg']} (training diverged); nothing was "
                        f"written for it, and a rerun with --out {out} resumes from the rows "
                        "already finished")
                rec = {**key, "mean_deg": h["learned_mean_deg"],
                       "physics_field_mean_deg": h["physics_field_mean_deg"],
                       "improvement_percent": h["improvement_percent"],
                       "n_wearers_tested": h["n_wearers"], "n_fixations": h["n_fixations"],
                       "train_seconds": s["training"].get("train_seconds")}
                write_json_atomic(done, rec)
            runs.append(rec)
        base_deg = runs[0]["physics_field_mean_deg"]
        tested, fixations = runs[0]["n_wearers_tested"], runs[0]["n_fixations"]
        means = [r["mean_deg"] for r in runs]
        mean = float(sum(means) / len(means))
        results[name] = {"table": tab, "net": net_label(cfg.layers, cfg.units),
                         "paper_net": _paper_net(name) if conditioned else "",
                         "mean_deg": mean,
                         "vs_physics_field_percent": 100.0 * (1.0 - mean / base_deg),
                         "layers": cfg.layers, "units": cfg.units, "loss": cfg.loss,
                         "representation": cfg.representation, "residual": cfg.residual,
                         "augment_count": cfg.augment_count, "conditioned": conditioned,
                         "train_seconds": sum(float(r["train_seconds"] or 0.0) for r in runs)}
        if seeds > 1:
            results[name]["seeds"] = [int(r["config"]["seed"]) for r in runs]
            results[name]["mean_deg_per_seed"] = means
        log(f"{name}: {mean:.4f}° over {seeds} seed(s) (physics + field {base_deg:.4f}°)")
    ref_deg = results[REFERENCE]["mean_deg"]
    for r in results.values():
        r["percent_vs_reference"] = 100.0 * (r["mean_deg"] / ref_deg - 1.0)
    spread = seed_statistics(results) if seeds > 1 else None
    report = {"scale": scale, "stage": "learned (cornn_wearer)", "reference": ref.to_dict(),
              "command": command,
              "rows": results, "physics_field_mean_deg": base_deg, "seeds": seeds,
              "seed_spread": spread,
              "data": (f"trained on {n_wearers} simulated wearers of cohort {spec.name!r} on the "
                       f"{grid} grid (each fitted under the prior on its 45 calibration "
                       f"fixations); tested on {tested} held-out wearers' {fixations} test fixations"),
              "paper_percent": PAPER_PERCENT,
              "note": (("small scale: the CorNN ablation's small budget (units / 5, 5 epochs of "
                        "60k samples, batch 2048, no dropout) on the learned stage's samples "
                        "(8 orientations within 45° per fixation)") if scale == "small" else
                       f"{scale} scale")
              + (f"; every row trained with {seeds} seeds, mean shown" if seeds > 1 else "")}
    write_json_atomic(out / "ablation.json", report)
    log(format_ablation(report))
    return report


def seed_statistics(results: dict) -> dict:
    """The training-noise SE of every row's change, from the seeds' spread.

    A row's relative SD over its ``K`` seeds (SD / mean of its per-seed errors) has only
    ``K - 1`` degrees of freedom, so each row's is floored at the typical one, the root of
    the rows' median relative variance (the median: "no residual", a net learning the whole
    map, trains far more noisily than the rest and would inflate a mean). A row's change
    against the reference, both means of ``K`` seeds, then gets
    ``SE = 100 · (m / m_ref) · √((cv_row² + cv_ref²) / K)`` percent, each cv floored so.
    Adds ``relative_sd``, ``percent_se`` and ``beyond_seed_noise`` (|change| > 2 SE) to the
    rows (the reference: its ``relative_sd``); returns the pooled figures.
    """
    import numpy as np

    per = {n: np.asarray(r["mean_deg_per_seed"], dtype=np.float64) for n, r in results.items()}
    k = min(len(p) for p in per.values())
    cv = {n: float(np.std(p, ddof=1) / np.mean(p)) for n, p in per.items()}
    typical = float(np.sqrt(np.median([c * c for c in cv.values()])))
    ref = results[REFERENCE]["mean_deg"]
    ref_cv = max(cv[REFERENCE], typical)
    for name, r in results.items():
        r["relative_sd"] = cv[name]
        if name == REFERENCE:
            continue
        row_cv = max(cv[name], typical)
        se = 100.0 * (r["mean_deg"] / ref) * float(np.sqrt((row_cv ** 2 + ref_cv ** 2) / k))
        r["percent_se"] = se
        r["beyond_seed_noise"] = bool(abs(r["percent_vs_reference"]) > 2.0 * se)
    return {"seeds_per_row": k, "typical_relative_sd": typical,
            "reference_relative_sd": cv[REFERENCE],
            "rule": "a row's change is told from reseeding when it exceeds 2 SE, SE = 100 · "
                    "(m / m_ref) · √((cv_row² + cv_ref²) / K), each cv at least the rows' "
                    "typical (root median) relative SD"}


def _finished(path: Path, key: dict) -> dict | None:
    """A (row, seed) result written by an earlier run with the same ``key``, or None (absent,
    unreadable or another configuration: trained again)."""
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or any(rec.get(k) != v for k, v in key.items()):
        return None
    return rec if isinstance(rec.get("mean_deg"), (int, float)) else None
