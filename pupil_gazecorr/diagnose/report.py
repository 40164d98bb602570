"""The diagnosis as JSON, as text, and as a usable extended model file.

JSON keys (DESIGN §10): ``discrepancy``, ``cause``, ``parameters``, ``intervals`` (Wald 95%
from the Gauss–Newton covariance), ``heldout_error_deg`` {``base``, ``extended``},
``gain_deg``, ``unexplained``, ``unexplained_covariate``, ``alternatives``, plus the evidence
behind them (every effect's held-out gain and p-value, the residual structure tests, what
the data can and cannot tell apart) and what the numbers were measured on.

The extended model file is ``{"effects": {name: [values]}, "device": DeviceModel.to_dict(),
"wearer_offsets_deg": {...}, "wearer_effects": {wearer: {name: [values]}} (only when the
effect differs between wearers), "provenance": {...}}``; :func:`load_extended_model` reads it
back for ``gazecorr simulate --model`` and for training.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..core.atomic import read_json
from ..core.errors import FormatError
from ..sim.effects import EFFECTS, effects_from_json
from ..sim.model import DeviceModel
from .search import Diagnosis

MODEL_SCHEMA = "gazecorr.extended_model/1"
Z95 = 1.959963984540054


def _f(x: float) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def _not_identifiable(dg: Diagnosis, noise_deg: float) -> list[str]:
    """Effects whose realistic signature, after the offsets, is below what the data resolve.

    A signature is visible when its χ² contribution (N·RMS²/σ²) exceeds 25 (5 σ).
    """
    out = []
    for name, r in dg.effects.items():
        if dg.n_fixations * r.signature_deg ** 2 / max(noise_deg, 1e-6) ** 2 < 25.0:
            out.append(name)
    return out


def to_json(dg: Diagnosis, source: str | None = None) -> dict:
    """The report as a JSON-ready dict."""
    rows = dg.heldout_rows
    base_err = float(np.mean(dg.base_heldout.errors_deg[rows])) if rows.any() else float("nan")
    final_err = (float(np.mean(dg.final_heldout.errors_deg[rows])) if rows.any()
                 else float("nan"))
    params: dict[str, float] = {}
    intervals: dict[str, list[float]] = {}
    if dg.cause:
        eff = EFFECTS[dg.cause]
        se = np.sqrt(np.clip(np.diag(dg.final.cov), 0, None))
        for p, v, s in zip(eff.params, dg.final.values, se):
            params[p] = float(v)
            intervals[p] = [_f(v - Z95 * s), _f(v + Z95 * s)]
    noise = float(np.sqrt(np.nanmean(dg.base.residuals_deg ** 2)))
    leftover = dg.leftover
    out = {
        "discrepancy": bool(dg.discrepancy),
        "cause": dg.cause,
        "explanation": EFFECTS[dg.cause].explanation if dg.cause else None,
        "signature": EFFECTS[dg.cause].signature if dg.cause else None,
        "parameters": params,
        "units": dict(zip(EFFECTS[dg.cause].params, EFFECTS[dg.cause].units)) if dg.cause else {},
        "intervals": intervals,
        "interval_kind": "Wald 95% (Gauss-Newton covariance, residual-variance scaled)",
        "heldout_error_deg": {"base": _f(base_err), "extended": _f(final_err)},
        "gain_deg": _f(base_err - final_err),
        "unexplained": bool(dg.unexplained),
        "unexplained_covariate": leftover.covariate if leftover else None,
        "unexplained_rms_deg": _f(leftover.rms_deg) if leftover else None,
        "alternatives": [{k: (_f(v) if isinstance(v, float) else v) for k, v in a.items()}
                         for a in dg.alternatives],
        "not_identifiable": _not_identifiable(dg, noise / math.sqrt(2)),
        "per_wearer": {w: {"parameters": v, "standard_errors": e}
                       for w, (v, e) in dg.per_wearer.items()},
        "varies_by_wearer": (None if dg.heterogeneity_p is None
                             else bool(dg.heterogeneity_p < 0.05)),
        "heterogeneity_p": _f(dg.heterogeneity_p) if dg.heterogeneity_p is not None else None,
        "effects": {
            n: {"gain_deg": _f(r.gain_deg), "p_value": _f(r.p_value), "confirmed": r.confirmed,
                "parameters": r.full.values.tolist(),
                "heldout_error_deg": _f(float(np.mean(r.heldout.errors_deg[rows])))
                if rows.any() else None,
                "signature_deg": _f(r.signature_deg),
                "collinearity": {k: _f(v) for k, v in dg.collinearity.get(n, {}).items()}}
            for n, r in dg.effects.items()},
        "structure": {
            "base": {k: {"F": _f(s.f), "p": _f(s.p), "dof": s.dof, "rms_deg": _f(s.rms_deg)}
                     for k, s in dg.structure_base.items()},
            "final": {k: {"F": _f(s.f), "p": _f(s.p), "dof": s.dof, "rms_deg": _f(s.rms_deg)}
                      for k, s in dg.structure_final.items()},
        },
        "data": {"source": source, "n_fixations": dg.n_fixations, "n_wearers": dg.n_wearers,
                 "n_heldout": int(rows.sum()),
                 "split": "location (5-degree checkerboard of target directions) x time "
                          "(halves of each wearer's session); fit on one cell, "
                          "test on the opposite one",
                 "base_rms_deg": _f(noise)},
        "offsets_deg": {w: [_f(v) for v in dg.final.offsets_deg[i]]
                        for i, w in enumerate(dg.data.wearers)} if dg.data else {},
    }
    return out


def to_text(rep: dict) -> str:
    """A human-readable summary of :func:`to_json`'s dict."""
    d = rep["data"]
    lines = [f"Diagnosis of {d['n_fixations']} fixations from {d['n_wearers']} wearer(s)"
             + (f" ({d['source']})" if d.get("source") else ""),
             f"Held-out split: {d['split']} ({d['n_heldout']} held-out fixations).", ""]
    h = rep["heldout_error_deg"]
    if rep["cause"]:
        lines.append(f"Discrepancy: yes. Cause: {rep['cause']}.")
        lines.append(f"  Why: {rep['explanation']}")
        lines.append(f"  Shows as: {rep['signature']}")
        for p, v in rep["parameters"].items():
            lo, hi = rep["intervals"][p]
            lines.append(f"  {p} = {v:.4g} {rep['units'][p]}  (95% interval {lo:.4g} … {hi:.4g})")
        lines.append(f"  Held-out mean error: base {h['base']:.3f}° → extended "
                     f"{h['extended']:.3f}° (gain {rep['gain_deg']:.3f}°).")
        if rep["varies_by_wearer"]:
            first = next(iter(rep["parameters"]))
            per = {w: v["parameters"][0] for w, v in rep["per_wearer"].items()}
            lines.append(f"  It differs between wearers (Cochran's Q p = "
                         f"{rep['heterogeneity_p']:.2g}); {first} per wearer: "
                         + ", ".join(f"{w} {v:.4g}" for w, v in per.items()))
    elif rep["discrepancy"]:
        lines.append("Discrepancy: yes, but no registered effect explains it.")
    else:
        lines.append("Discrepancy: none found. The base model (nominal device + per-wearer "
                     f"offsets) fits: held-out mean error {h['base']:.3f}°.")
    if rep["unexplained"]:
        lines.append(f"Unexplained structure left along '{rep['unexplained_covariate']}' "
                     f"(RMS {rep['unexplained_rms_deg']:.3f}°).")
    for a in rep["alternatives"]:
        if a["reason"] == "partial":
            lines.append(f"  {a['effect']} improves held-out error but only mimics part of it "
                         f"(explains {a['explained_fraction']:.0%} of the structure).")
        else:
            lines.append(f"  Cannot be told apart from the cause on these data: {a['effect']} "
                         f"(held-out {a['heldout_error_deg']:.3f}°, p = {a['p_vs_cause']:.2g}).")
    if rep["not_identifiable"]:
        lines.append("Not identifiable on these data (absorbed by the per-wearer offsets at "
                     f"realistic magnitudes): {', '.join(rep['not_identifiable'])}.")
    lines.append("")
    lines.append("Effect          held-out gain   p (paired, 1-sided)   confirmed")
    for n, e in rep["effects"].items():
        lines.append(f"{n:15s} {e['gain_deg']:+10.4f}°   {e['p_value']:12.3g}        "
                     f"{'yes' if e['confirmed'] else 'no'}")
    return "\n".join(lines) + "\n"


def save_model(path: str | Path, dg: Diagnosis, device: DeviceModel | None = None,
               source: str | None = None) -> Path:
    """Write the extended model (nominal device + diagnosed effect) atomically."""
    from ..core.atomic import atomic_write_json

    dev = device or DeviceModel(camera=dg.data.camera)
    effects = {dg.cause: dg.final.values.tolist()} if dg.cause else {}
    per_wearer = ({w: {dg.cause: v} for w, (v, _) in dg.per_wearer.items()}
                  if dg.cause and dg.heterogeneity_p is not None and dg.heterogeneity_p < 0.05
                  else {})
    doc = {"schema": MODEL_SCHEMA, "effects": effects, "device": dev.to_dict(),
           "wearer_effects": per_wearer,
           "wearer_offsets_deg": {w: dg.final.offsets_deg[i].tolist()
                                  for i, w in enumerate(dg.data.wearers)},
           "provenance": {"made_by": "gazecorr diagnose", "source": source,
                          "n_fixations": dg.n_fixations}}
    atomic_write_json(path, doc)
    return Path(path)


def load_extended_model(path: str | Path) -> tuple[DeviceModel, dict[str, list[float]]]:
    """Read an extended model file → (nominal DeviceModel, {effect: values}).

    Apply it with ``sim.effects.apply_effects(device, wearer, effects)`` for each wearer
    (effects such as ``angular_gain`` and ``drift`` act on the wearer).

    Raises
    ------
    FormatError
        The file is not JSON, lacks ``effects``/``device``, names an unknown effect or gives
        the wrong number of values.
    """
    p = Path(path)
    doc = read_json(p)
    if "effects" not in doc or "device" not in doc:
        raise FormatError(f"{p}: an extended model needs keys 'effects' and 'device'")
    effects = effects_from_json(doc["effects"], str(p))
    try:
        device = DeviceModel.from_dict(doc["device"])
    except (KeyError, TypeError, ValueError) as exc:
        raise FormatError(f"{p}: 'device': {exc!r}") from exc
    return device, effects
