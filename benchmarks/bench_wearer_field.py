"""Per-wearer error fields, the cohort prior and the stated uncertainty: the acceptance numbers
of docs/plugin.md ("Per-wearer error field") on simulated cohorts, against the oracle floor.

Cohorts (simulated with the pinned forward model; the paper's desk grid, 10 × 8 targets at
50, 65, 80, 100, 130 cm; the evaluation's split: 45 calibration fixations per wearer, the
other 355 tested):

- ``default``: the default paper cohort, ``sim.protocols.default_cohort(seed)`` — what
  ``gazecorr simulate --protocol paper --seed SEED`` writes (re-measured on the recalibrated
  cohort by the same command once ``default_cohort`` changes);
- ``field``: the earlier per-wearer geometry benchmark's spread cohort (eyes SD 4 mm per
  axis, gains U(0.95, 1.05), noise 0.35°) with the default cohort's error fields
  (``--field-sd 0.45``): ``bench_wearer_geometry.geometry_cohort``, an Invisible cohort; for
  other glasses the same spreads on them (``training.cohorts.spread_spec``);
- ``measured``: eye spreads from measured wearers (default: the registry's
  ``DeviceSpec.wearer_eye_sd_mm``, the walking task's quartiles by diagnose's table fit;
  ``--walking`` runs that fit on another table, ``--spread-report`` reads a diagnose
  report's ``devices.<glasses>.spread``), the eye's depth SD 5 mm, the rest as the default
  cohort, per-wearer noise log-normal (``training.cohorts``).

Methods, all in the same run on the same data and split: ``oracle`` (the floor),
``cornn``, ``cornn+calnn``, ``geometry`` (eye, gain, bias; no prior, no field),
``geometry+field`` (eye, gain, bias and error field under the glasses' bundled cohort prior),
``geometry+field+net`` (the same, then the bundled learned stage, where there is one),
``geometry+cornn``, and ``geometry+field@wizard`` (the wizard's budget: 21 of the
calibration fixations at 50, 65, 80 cm; tested at all five distances). Each states its
68 % radius (the runtime's uncertainty), which is checked against its errors per distance.

Run: ``python benchmarks/bench_wearer_field.py [--seed 0] [--json OUT]``
(``--cohorts default,field,measured``; ``--glasses``).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

METHODS = ("oracle", "cornn", "cornn+calnn", "geometry", "geometry+field",
           "geometry+field+net", "geometry+cornn", "geometry+field@wizard")
#: The issue's acceptance (docs/plugin.md).
TARGETS = {"default": (1.10, 1.15), "field": (1.15, 1.25)}
WIZARD_TARGET = 1.3
NO_WORSE_DEG = 0.05
COVERAGE_TOL = 0.07
TWICE_MIN = 0.93
CORRELATION_MIN = 0.8
WALKING = "data/parallax-walking/offset_vs_distance.csv"


def method_field_wizard(calib, test, context=None):
    """``geometry+field`` calibrated on the wizard's budget only (21 fixations, 50–80 cm)."""
    import numpy as np
    from bench_wearer_geometry import WIZARD_DISTANCES_MM

    from pupil_gazecorr.evaluation.methods import geometry as gm

    fx = calib.fixations
    col, row = fx["target_col"].to_numpy(), fx["target_row"].to_numpy()
    keep = (np.isin(fx["distance_mm"].to_numpy(), WIZARD_DISTANCES_MM)
            & ~((col == 4) & np.isin(row, (0, 7))))      # the 3 × 3 less top/bottom middle
    return gm.method_geometry_field(calib.subset(keep), test, context)


def register() -> None:
    """The methods, registered directly (a fresh checkout's entry points may be older)."""
    from pupil_gazecorr.evaluation.methods import cornn as cm
    from pupil_gazecorr.evaluation.methods import geometry as gm
    from pupil_gazecorr.evaluation.methods import oracle as om
    from pupil_gazecorr.evaluation.registry import register_method

    for name, fn in (("oracle", om.method_oracle), ("cornn", cm.method_cornn),
                     ("cornn+calnn", cm.method_cornn_calnn), ("geometry", gm.method_geometry),
                     ("geometry+field", gm.method_geometry_field),
                     ("geometry+field+net", gm.method_geometry_field_net),
                     ("geometry+cornn", gm.method_geometry_cornn),
                     ("geometry+field@wizard", method_field_wizard)):
        register_method(name, fn)


def cohort(kind: str, seed: int, glasses: str, spread: dict | None):
    """(dataset, truth, description) of a cohort."""
    from training.cohorts import default_cohort_dataset, measured_spec, simulate_cohort

    if kind == "default":
        ds, truth = default_cohort_dataset(seed, glasses)
        return ds, truth, (f"default paper cohort (sim.protocols.default_cohort, seed {seed}, "
                           "20 wearers)")
    if kind == "field" and glasses == "invisible":
        from bench_wearer_geometry import geometry_cohort
        ds, truth = geometry_cohort("spread", 12, seed, 0.45)
        return ds, truth, ("spread cohort of bench_wearer_geometry (12 wearers, eyes SD 4 mm, "
                           "gains U(0.95, 1.05), noise 0.35°) with error fields SD 0.45°")
    if kind == "field":   # that benchmark's cohort is Invisible's; the same spreads on these
        from training.cohorts import spread_spec
        ds, truth = simulate_cohort(spread_spec(glasses), 12, seed)
        return ds, truth, (f"the same spreads on {glasses} (training.cohorts.spread_spec: 12 "
                           "wearers, eyes SD 4 mm, gain SD 0.029, noise 0.35°, error fields "
                           "SD 0.45°)")
    if kind == "measured":
        spec = measured_spec(spread, glasses)
        ds, truth = simulate_cohort(spec, 20, seed)
        return ds, truth, (f"measured spreads (eye SD {spec.eye_sd_mm[0]:.1f} / "
                           f"{spec.eye_sd_mm[1]:.1f} / {spec.eye_sd_mm[2]:.1f} mm from "
                           f"{spread.get('source', '?')}), 20 wearers, seed {seed}")
    raise SystemExit(f"unknown cohort {kind!r}")


def run(kind: str, seed: int, glasses: str, spread: dict | None) -> dict:
    import numpy as np

    from pupil_gazecorr.evaluation import harness
    from pupil_gazecorr.evaluation.registry import EvalContext

    ds, truth, what = cohort(kind, seed, glasses, spread)
    t0 = time.perf_counter()
    res = harness.evaluate(ds, METHODS, EvalContext(truth=truth))
    out = {"cohort": kind, "what": what, "seed": seed, "glasses": glasses, "data": res["data"],
           "split": {k: res["split"][k] for k in ("calibration", "n_calibration", "n_test",
                                                 "n_wearers")},
           "n_test_fixations": res["n_fixations"], "seconds": time.perf_counter() - t0,
           "skipped": res["skipped"], "methods": {}}
    oracle = res["methods"].get("oracle")
    for name, m in res["methods"].items():
        row = {"mean_deg": m["mean_deg"],
               "per_distance": {k: v["mean_deg"] for k, v in m["per_distance"].items()},
               "per_wearer": {k: v["mean_deg"] for k, v in m["per_wearer"].items()}}
        if oracle:
            row["ratio_to_oracle"] = m["mean_deg"] / oracle["mean_deg"]
            row["ratio_to_oracle_per_distance"] = {
                k: v["mean_deg"] / oracle["per_distance"][k]["mean_deg"]
                for k, v in m["per_distance"].items()}
        if "uncertainty" in m:
            u = m["uncertainty"]
            row["uncertainty"] = {
                "within": u["within"], "within_2x": u["within_2x"],
                "mean_radius_deg": u["mean_radius_deg"], "wearer_correlation": u["wearer_correlation"],
                "wearer_radius_cv": u.get("wearer_radius_cv", float("nan")),
                "wearer_correlation_ceiling": u.get("wearer_correlation_ceiling", float("nan")),
                "per_distance": {k: {"within": v["within"], "within_se": v.get("within_se"),
                                     "within_2x": v["within_2x"],
                                     "mean_radius_deg": v["mean_radius_deg"]}
                                 for k, v in u["per_distance"].items()}}
        out["methods"][name] = row
    geo = out["methods"].get("geometry")
    for name in ("geometry+field", "geometry+field+net", "geometry+field@wizard"):
        m = out["methods"].get(name)
        if m and geo:
            diffs = [m["per_wearer"][w] - geo["per_wearer"][w] for w in geo["per_wearer"]]
            m["worst_wearer_vs_geometry_deg"] = float(np.max(diffs))
    return out


def checks(results: list[dict]) -> dict:
    """The acceptance items, each True/False with its number (None: not applicable)."""
    from pupil_gazecorr.evaluation.metrics import wearer_blind, wearer_ceiling

    out: dict = {}
    per_wearer = ("geometry+field", "geometry+field+net", "geometry+cornn", "geometry")
    for r in results:
        ms, c = r["methods"], r["cohort"]
        if "oracle" not in ms:
            continue
        cands = {n: ms[n] for n in per_wearer if n in ms}
        best = min(cands, key=lambda n: cands[n]["ratio_to_oracle"])
        first = next(iter(ms[best]["ratio_to_oracle_per_distance"]))
        b = ms[best]
        if c in TARGETS:
            lim_all, lim_50 = TARGETS[c]
            out[f"{c}: best per-wearer method ({best}) ≤ {lim_all}× oracle overall"] = (
                b["ratio_to_oracle"] <= lim_all, round(b["ratio_to_oracle"], 3))
            out[f"{c}: best per-wearer method ({best}) ≤ {lim_50}× oracle at 50 cm"] = (
                b["ratio_to_oracle_per_distance"][first] <= lim_50,
                round(b["ratio_to_oracle_per_distance"][first], 3))
        if "geometry+field@wizard" in ms:
            w = ms["geometry+field@wizard"]
            out[f"{c}: wizard budget (21 fixations, 3 distances) ≤ {WIZARD_TARGET}× overall"] = (
                w["ratio_to_oracle"] <= WIZARD_TARGET, round(w["ratio_to_oracle"], 3))
        for n in ("geometry+field", "geometry+field+net"):
            if n in ms and "worst_wearer_vs_geometry_deg" in ms[n]:
                v = ms[n]["worst_wearer_vs_geometry_deg"]
                out[f"{c}: no wearer worse than geometry by > {NO_WORSE_DEG}° ({n})"] = (
                    v <= NO_WORSE_DEG, round(v, 3))
        for n, m in ms.items():
            u = m.get("uncertainty")
            if not u:
                continue
            worst = max(u["per_distance"].values(), key=lambda v: abs(v["within"] - 0.68))
            dev = abs(worst["within"] - 0.68)
            se = worst.get("within_se")
            twice = min(v["within_2x"] for v in u["per_distance"].values())
            # the worst distance's SE with the wearers as the unit (a cohort of 12–20 wearers
            # moves a radius blind to the wearer by several points): context, not a pass
            out[f"{c}: {n}: within its 68 % radius ±{COVERAGE_TOL:.2f} at every distance"] = (
                dev <= COVERAGE_TOL,
                round(dev, 3) if se is None or not math.isfinite(se)
                else f"{dev:.3f} (SE {se:.3f}, wearers as the unit)")
            out[f"{c}: {n}: ≥ {TWICE_MIN:.0%} within twice it at every distance"] = (
                twice >= TWICE_MIN, round(twice, 3))
            rho, cv = u["wearer_correlation"], u.get("wearer_radius_cv", float("nan"))
            key = f"{c}: {n}: radius–error correlation across wearers ≥ {CORRELATION_MIN}"
            ceiling = wearer_ceiling(u)
            if wearer_blind(u):
                out[key] = (None, f"n/a: the radius does not depend on the wearer (SD/mean "
                                  f"{cv:.3f} across wearers; r = {rho:.2f} is noise)")
            elif math.isfinite(ceiling) and ceiling < CORRELATION_MIN:
                out[key] = (None, f"n/a: the wearers' mean errors differ too little beyond "
                                  f"their fixations' scatter for any radius to reach "
                                  f"{CORRELATION_MIN} (ceiling {ceiling:.2f}; r = {rho:.2f})")
            else:
                out[key] = (bool(rho >= CORRELATION_MIN) if math.isfinite(rho) else False,
                            None if not math.isfinite(rho) else round(rho, 3))
    return out


def print_table(r: dict) -> None:
    print(f"\n{r['cohort']}: {r['what']} ({r['data']}); {r['n_test_fixations']} test fixations, "
          f"calibration {r['split']['n_calibration']}; {r['seconds']:.0f} s")
    names = list(r["methods"])
    dists = list(r["methods"][names[0]]["per_distance"])
    print(f"{'method':24s} {'all':>7s} " + " ".join(f"{d:>7s}" for d in dists)
          + "  ×oracle (all, 50)  within68 per distance           2x   r")
    for n in names:
        m = r["methods"][n]
        rat = m.get("ratio_to_oracle_per_distance", {})
        line = (f"{n:24s} {m['mean_deg']:7.3f} " + " ".join(f"{m['per_distance'][d]:7.3f}" for d in dists)
                + f"  {m.get('ratio_to_oracle', float('nan')):.3f}, {rat.get(dists[0], float('nan')):.3f}")
        u = m.get("uncertainty")
        if u:
            line += ("   " + " ".join(f"{100 * u['per_distance'][d]['within']:3.0f}±"
                                     f"{100 * (u['per_distance'][d].get('within_se') or 0):<2.0f}"
                                     for d in dists)
                     + f"   {100 * u['within_2x']:4.0f} {u['wearer_correlation']:5.2f}"
                     + f" (≤ {u.get('wearer_correlation_ceiling', float('nan')):.2f})")
        print(line)
    if r["skipped"]:
        print("skipped:", r["skipped"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--glasses", default="invisible", choices=("invisible", "neon"))
    ap.add_argument("--cohorts", default="default,field,measured")
    ap.add_argument("--walking", type=Path, default=None,
                    help="a walking-form table whose spread to use (default: the registry's, "
                         f"which is diagnose's fit of {WALKING})")
    ap.add_argument("--spread-report", type=Path, default=None,
                    help="a gazecorr diagnose report with devices.<glasses>.spread")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    from training.cohorts import measured_spread, registry_spread, spread_from_report

    register()
    spread = (spread_from_report(a.spread_report, a.glasses) if a.spread_report else
              measured_spread(a.walking, a.glasses) if a.walking else
              registry_spread(a.glasses))
    results = [run(k, a.seed, a.glasses, spread) for k in a.cohorts.split(",")]
    for r in results:
        print_table(r)
    acc = checks(results)
    print("\nacceptance:")
    for k, (ok, v) in acc.items():
        print(f"  {'n/a ' if ok is None else 'PASS' if ok else 'FAIL'}  {k}: {v}")
    if a.json:
        from pupil_gazecorr.core.atomic import atomic_write_json
        from pupil_gazecorr.correction.prior import bundled_prior
        atomic_write_json(a.json, {"results": results,
                                   "acceptance": {k: {"pass": ok, "value": v}
                                                  for k, (ok, v) in acc.items()},
                                   "prior": bundled_prior(a.glasses).identity(),
                                   "command": " ".join(["python", *sys.argv])})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
