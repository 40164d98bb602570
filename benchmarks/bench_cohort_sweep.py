"""Can the default cohort meet the seed paper's Baseline figures at the measured parallax?

Issue 20 asks the default paper cohort, at the registry's geometry, for the paper's Baseline
(Fig. 5: mean 2.5 ± 0.25°, SD 1.6 ± 0.4°) and its 50 → 130 cm fall (Fig. 6a: 2–3×) at each
of seeds 0–3. The cohort's eyes have the walking table's spread between wearers (Niehorster
et al.; ``DeviceSpec.wearer_eye_sd_mm``, 95 % interval 10.3–26.9 mm in x for Pupil
Invisible) and its bias the SD of ``sim.protocols.COHORT_BIAS_SD_DEG``. This sweep scales
both: every wearer of ``default_cohort(seed)`` keeps their draws, with their bias × ``b`` and
their eye offset × ``e``, and the desk grid's Baseline (``gazecorr evaluate``'s method, test
split: 7,100 fixations per seed; simulated) is measured at each (b, e). It tells where, if
anywhere, all four seeds meet every figure at once, and whether that is inside what the
walking table measured.

Run: ``python benchmarks/bench_cohort_sweep.py [--bias 0.8,…] [--eye 1,…]``
(``benchmarks/results/cohort_sweep.json``; about 1 s per point on one core).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SEEDS = (0, 1, 2, 3)
#: The acceptance (issue 20): Baseline mean, SD and the 50 → 130 cm fall, per seed.
MEAN, SD, FALL = (2.25, 2.75), (1.2, 2.0), (2.0, 3.0)
#: The walking table's 95 % interval of the Invisible eye spread in x (mm; docs/real-data.md).
WALKING_EYE_X_MM = (10.3, 26.9)


def point(bias_factor: float, eye_factor: float, seed: int, device, robot) -> dict:
    """The Baseline of the default cohort at ``seed`` with its biases and eyes scaled
    (``robot``: that seed's training-wearer dataset, which the scaling does not touch)."""
    from pupil_gazecorr.core.dataset import Dataset
    from pupil_gazecorr.evaluation import EvalContext, evaluate
    from pupil_gazecorr.sim import protocols

    cohort = [dataclasses.replace(
        w, bias_deg=tuple(bias_factor * b for b in w.bias_deg),
        eye_offset_mm=tuple(eye_factor * v for v in w.eye_offset_mm))
        for w in protocols.default_cohort(seed, device=device.name)]
    fx, meta, truth = protocols.desk_grid(cohort, seed, device=device)
    b = evaluate(Dataset(None, fx, meta), ["baseline"],
                 EvalContext(robot, truth=truth))["methods"]["baseline"]
    per = b["per_distance"]
    return {"mean_deg": b["mean_deg"], "sd_deg": b["sd_deg"],
            "fall_50_to_130": per["500"]["mean_deg"] / per["1300"]["mean_deg"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bias", default="0.8,1.0,1.03,1.06,1.09,1.12,1.15,1.2,1.3,1.5",
                    help="factors on the cohort's bias SD")
    ap.add_argument("--eye", default="1.0,1.25,1.5,1.7,1.76,1.9,2.0,2.1,2.5",
                    help="factors on the measured eye spread (1.76: the walking table's upper "
                         "95 %% bound)")
    ap.add_argument("--json", default="benchmarks/results/cohort_sweep.json")
    args = ap.parse_args()
    from pupil_gazecorr.core.atomic import atomic_write_json
    from pupil_gazecorr.core.dataset import Dataset
    from pupil_gazecorr.core.device import device_spec
    from pupil_gazecorr.sim import protocols
    from pupil_gazecorr.sim.model import DeviceModel

    dev = DeviceModel.for_device("invisible")
    robots = {s: Dataset(None, *protocols.robot_grid(s, device=dev)[:2]) for s in SEEDS}
    sd_x = device_spec("invisible").wearer_eye_sd_mm[0]
    t0 = time.time()
    rows = []
    for bf in (float(v) for v in args.bias.split(",")):
        for ef in (float(v) for v in args.eye.split(",")):
            runs = {str(s): point(bf, ef, s, dev, robots[s]) for s in SEEDS}
            met = {k: all(lo <= r[key] <= hi for r in runs.values())
                   for k, key, (lo, hi) in (("mean", "mean_deg", MEAN), ("sd", "sd_deg", SD),
                                            ("fall", "fall_50_to_130", FALL))}
            eye_x = ef * sd_x
            rows.append({"bias_factor": bf, "eye_factor": ef,
                         "bias_sd_deg": [bf * v for v in protocols.COHORT_BIAS_SD_DEG],
                         "eye_x_sd_mm": eye_x,
                         "eye_inside_walking_interval": WALKING_EYE_X_MM[0] <= eye_x
                         <= WALKING_EYE_X_MM[1],
                         "seeds": runs, "met": met, "all_met": all(met.values())})
            print(f"bias ×{bf:.2f}  eye ×{ef:.2f} ({eye_x:4.1f} mm): mean "
                  + " ".join(f"{r['mean_deg']:.2f}" for r in runs.values()) + "  fall "
                  + " ".join(f"{r['fall_50_to_130']:.2f}" for r in runs.values())
                  + ("  ALL MET" if rows[-1]["all_met"] else ""), flush=True)
    inside = [r for r in rows if r["eye_inside_walking_interval"] and r["all_met"]]
    out = {"what": "the default paper cohort's Baseline (simulated, desk test split, 7,100 "
                   "fixations per seed) with its bias SD and eye spread scaled, against issue "
                   "20's acceptance at seeds 0-3", "acceptance": {
                       "mean_deg": MEAN, "sd_deg": SD, "fall_50_to_130": FALL},
           "walking_eye_x_sd_mm_95": WALKING_EYE_X_MM, "measured_eye_x_sd_mm": sd_x,
           "registry_bias_sd_deg": list(protocols.COHORT_BIAS_SD_DEG), "rows": rows,
           "all_met_inside_walking_interval": len(inside),
           "all_met_anywhere": sum(r["all_met"] for r in rows), "wall_s": time.time() - t0}
    atomic_write_json(args.json, out)
    print(f"every figure at every seed: {out['all_met_anywhere']} of {len(rows)} points; "
          f"{len(inside)} with the eye spread inside the walking table's 95 % interval")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
