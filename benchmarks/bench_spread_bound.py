"""How well any table of issue 20's shape can tell the spread between wearers: the same
REML estimator diagnose uses (``diagnose.table_spread.random_effects_sd``), given each
wearer's estimate with its *exact* standard error and no model misfit, scored as
``bench_table_diagnosis.py`` scores diagnose (within ±25 % of the 12 wearers' own SD).

The per-wearer SEs are the ones diagnose's table fit reports on the benchmark's own
per-wearer validation tables (``bench_table_diagnosis.make_table``, truth ``other``: five
tables per device); each simulated cohort draws 12 wearers' true values from the
glasses' spread (``core.device`` ``wearer_eye_sd_mm``; gain SD 0.025) and 12 of those SEs.
What diagnose reaches on the real tables (``benchmarks/results/table_diagnosis.json``)
against this bound says whether its misses are the estimator's or the data's.

Run: ``python benchmarks/bench_spread_bound.py [--cohorts 2000] [--json OUT]``
(≈ 1 min). Simulated.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

KEYS = {"eye_x_mm": "eye_x_mm_sd", "eye_y_mm": "eye_y_mm_sd", "gain": "gain_sd"}
GAIN_SD = 0.025      # bench_table_diagnosis: gains N(0.975, 0.025) on truth "other"
TOLERANCE = 0.25


def per_wearer_se(device: str, n_tables: int = 5) -> dict[str, list[float]]:
    """The SEs diagnose's table fit states for each wearer of the benchmark's tables."""
    import bench_table_diagnosis as btd

    from pupil_gazecorr.diagnose.table_fit import fit_device

    out: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(n_tables):
            table, _ = btd.make_table(device, "per-wearer", "other", seed, Path(tmp))
            for w in fit_device(table, device)["wearers"].values():
                for k in KEYS:
                    if k in w["se"] and k not in w["at_bound"]:
                        out.setdefault(k, []).append(float(w["se"][k]))
    return out


def bound(device: str, n_cohorts: int, seed: int = 0) -> dict:
    import numpy as np

    from pupil_gazecorr.core.device import device_spec
    from pupil_gazecorr.diagnose.table_spread import random_effects_sd

    sd = device_spec(device).wearer_eye_sd_mm
    taus = {"eye_x_mm": float(sd[0]), "eye_y_mm": float(sd[1]), "gain": GAIN_SD}
    rng = np.random.default_rng(seed)
    out = {}
    for k, ses in per_wearer_se(device).items():
        s = np.asarray(ses)
        ratios = []
        for _ in range(n_cohorts):
            theta = rng.normal(0.0, taus[k], 12)
            si = rng.choice(s, 12)
            est = random_effects_sd(theta + rng.normal(0.0, si), si)["value"]
            ratios.append(est / theta.std(ddof=1))
        r = np.asarray(ratios)
        out[KEYS[k]] = {"sd": taus[k], "se_median": float(np.median(s)),
                        "se_over_sd": float(np.median(s) / taus[k]), "n_se": int(s.size),
                        "within_25pct": float(np.mean(np.abs(r - 1.0) <= TOLERANCE)),
                        "median_ratio": float(np.median(r)), "n_cohorts": n_cohorts}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cohorts", type=int, default=2000)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    res = {d: bound(d, a.cohorts) for d in ("invisible", "neon")}
    missing = [f"{d} {key}" for d, r in res.items() for key in KEYS.values() if key not in r]
    if missing:   # a parameter no table fit told: the bound would be silently partial
        raise SystemExit(f"no per-wearer SE for {', '.join(missing)}: nothing to bound")
    measured = Path(__file__).parent / "results" / "table_diagnosis.json"
    got = {}
    if measured.is_file():
        cases = json.loads(measured.read_text())["cases"]
        got = {d: cases.get(f"{d}/per-wearer/other", {}).get("summary", {}).get("spread", {})
               for d in res}
    print("spread SD within ±25 % of the 12 wearers' own (simulated)")
    print(f"{'':26s}{'SE/SD':>7s}{'bound':>8s}{'diagnose':>10s}")
    for d, r in res.items():
        for key, v in r.items():
            g = got.get(d, {}).get(key, {}).get("within_25pct")
            print(f"{d + ' ' + key:26s}{v['se_over_sd']:7.2f}{100 * v['within_25pct']:7.0f}%"
                  + (f"{100 * g:9.0f}%" if g is not None else f"{'—':>10s}"))
    if a.json:
        from pupil_gazecorr.core.atomic import atomic_write_json
        atomic_write_json(a.json, {"what": __doc__.split("\n\n")[0], "bound": res,
                                   "diagnose_per_wearer_other": got,
                                   "command": " ".join(["python", *sys.argv])})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
