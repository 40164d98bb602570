"""The evaluation's tables and figures: mean ± SD per method and distance, per wearer."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.atomic import atomic_open
from .metrics import wearer_blind, wearer_ceiling


def format_table(result: dict) -> str:
    """A plain-text table: mean ± SD per method, overall and per distance."""
    methods = result["methods"]
    if not methods:
        return "no method ran"
    dists = list(next(iter(methods.values()))["per_distance"])
    head = f"{'method':<18}{'all':>13}" + "".join(f"{d + ' mm':>13}" for d in dists)
    lines = [head, "-" * len(head)]
    for name, m in methods.items():
        cells = [f"{m['mean_deg']:.2f} ± {m['sd_deg']:.2f}"]
        cells += [f"{m['per_distance'][d]['mean_deg']:.2f} ± {m['per_distance'][d]['sd_deg']:.2f}"
                  for d in dists]
        lines.append(f"{name:<18}" + "".join(f"{c:>13}" for c in cells))
    sp = result["split"]
    lines.append(f"angular error (deg, paper Eq. 7) on {result['n_fixations']} test fixations of "
                 f"{sp['n_wearers']} wearers ({result['data']} data); calibration: "
                 f"{sp['calibration']} ({sp['n_calibration']} fixations)")
    for name, why in result.get("skipped", {}).items():
        lines.append(f"skipped {name}: {why}")
    unc = format_uncertainty(result)
    if unc:
        lines += ["", unc]
    return "\n".join(lines)


def format_uncertainty(result: dict) -> str:
    """The stated uncertainty against the errors: the fraction of test errors within the
    stated radius (overall and per distance), within twice it, and the correlation across
    wearers of the mean radius with the mean error, "n/a" where the radius does not depend
    on the wearer, and that correlation's ceiling set by the wearers' own errors ("" when no
    method states one). The overall fraction's SE counts wearers, not fixations."""
    rows = {n: m["uncertainty"] for n, m in result["methods"].items() if "uncertainty" in m}
    if not rows:
        return ""
    first = next(iter(rows.values()))
    dists = list(first["per_distance"])
    cov = first["stated_coverage"]
    head = (f"{'uncertainty':<18}{'within':>8}{'SE':>6}" + "".join(f"{d + ' mm':>9}" for d in dists)
            + f"{'2x':>7}{'radius':>8}{'r(wearer)':>10}{'ceiling':>9}")
    lines = [f"stated uncertainty: a 2D radius holding {100 * cov:.0f} % of errors; fraction "
             "of test errors within it", head, "-" * len(head)]
    for name, u in rows.items():
        se = u.get("within_se", float("nan"))
        lines.append(f"{name:<18}{100 * u['within']:>7.1f}%{100 * se:>6.1f}"
                     + "".join(f"{100 * u['per_distance'][d]['within']:>8.1f}%" for d in dists)
                     + f"{100 * u['within_2x']:>6.1f}%{u['mean_radius_deg']:>7.2f}°"
                     + (f"{'n/a':>10}" if wearer_blind(u) else f"{u['wearer_correlation']:>10.2f}")
                     + f"{wearer_ceiling(u):>9.2f}")
    if any(wearer_blind(u) for u in rows.values()):
        lines.append("n/a: the method's radius is the same for every wearer (no calibration), so "
                     "its correlation with their errors would be noise")
    lines.append("SE: the overall fraction's standard error, in points, with the wearer as the "
                 "unit (a wearer's fixations fall inside or outside together)")
    lines.append("ceiling: the highest r(wearer) any radius could reach, the square root of how "
                 "reproducible the wearers' mean errors are (1 - their fixations' scatter / their spread)")
    return "\n".join(lines)


def write_figures(result: dict, out_dir: str | Path) -> list[Path]:
    """PNG figures in the spirit of the paper's Figs. 5–6; returns their paths.

    ``methods.png`` — mean ± SD per method; ``per_wearer.png`` — per wearer and method;
    ``per_distance.png`` — mean ± SD against distance per method.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    methods = result["methods"]
    names = list(methods)
    caption = (f"{result['data']} data, {result['n_fixations']} test fixations, "
               f"{result['split']['n_wearers']} wearers")
    paths: list[Path] = []

    def save(fig, name: str) -> None:
        fig.tight_layout()
        paths.append(out / name)
        try:
            with atomic_open(paths[-1], "wb") as fh:
                fig.savefig(fh, format="png", dpi=110)
        finally:
            plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.bar(names, [methods[n]["mean_deg"] for n in names],
           yerr=[methods[n]["sd_deg"] for n in names], capsize=4, color="tab:blue")
    ax.set_ylabel("angular error (deg)")
    ax.set_title(f"Error per method (mean ± SD)\n{caption}", fontsize=9)
    ax.tick_params(axis="x", rotation=30)
    save(fig, "methods.png")

    wearers = list(next(iter(methods.values()))["per_wearer"]) if names else []
    fig, ax = plt.subplots(figsize=(min(14, max(6, 0.5 * len(wearers) + 2)), 4))
    width = 0.8 / max(1, len(names))
    x = np.arange(len(wearers))
    for i, n in enumerate(names):
        pw = methods[n]["per_wearer"]
        ax.bar(x + i * width - 0.4 + width / 2, [pw[w]["mean_deg"] for w in wearers], width,
               yerr=[pw[w]["sd_deg"] for w in wearers], capsize=1.5, label=n)
    ax.set_xticks(x, wearers, rotation=90, fontsize=7)
    ax.set_ylabel("angular error (deg)")
    ax.set_title(f"Error per wearer (mean ± SD)\n{caption}", fontsize=9)
    ax.legend(fontsize=7)
    save(fig, "per_wearer.png")

    fig, ax = plt.subplots(figsize=(6, 4))
    for i, n in enumerate(names):
        pd_ = methods[n]["per_distance"]
        d = np.array([float(k) for k in pd_]) / 10.0
        ax.errorbar(d + (i - len(names) / 2) * 0.6, [v["mean_deg"] for v in pd_.values()],
                    yerr=[v["sd_deg"] for v in pd_.values()], marker="o", capsize=3, label=n)
    ax.set_xlabel("distance (cm)")
    ax.set_ylabel("angular error (deg)")
    ax.set_title(f"Error against distance (mean ± SD)\n{caption}", fontsize=9)
    ax.legend(fontsize=7)
    save(fig, "per_distance.png")
    return paths

