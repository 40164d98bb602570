"""``table_fit.png``: measured offsets vs distance beside the nominal and extended models."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .tables import AccuracyTable


def write_table_figure(table: AccuracyTable, rep: dict, out_dir: str | Path,
                       name: str = "table_fit.png") -> Path:
    """One row per device, one column per component: per distance the measured offset
    (mean over the table's rows there; bars ± the rows' SE where given), the nominal
    (first-estimate) model and the extended model, each with its fitted constants."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from ..core.atomic import atomic_open

    devs = list(rep["devices"])
    fig, axes = plt.subplots(len(devs), 2, figsize=(10, 3.6 * len(devs)), squeeze=False)
    for i, dev in enumerate(devs):
        d = rep["devices"][dev]
        t = table.select(table.device == dev)
        z = np.asarray(d["distances_mm"])
        u, inv = np.unique(z, return_inverse=True)

        def per_distance(a, u=u, inv=inv):
            a = np.asarray(a, dtype=np.float64)
            s = np.zeros((len(u), 2))
            np.add.at(s, inv, a)
            return s / np.bincount(inv, minlength=len(u))[:, None]

        meas = per_distance(t.offsets_deg)
        se = t.standard_error_deg()
        for j, comp in enumerate(("horizontal (x)", "vertical (y)")):
            ax = axes[i, j]
            if np.all(np.isfinite(se)):
                e = np.sqrt(per_distance(se ** 2)[:, j] / np.bincount(inv)[:, None][:, 0])
                ax.errorbar(u, meas[:, j], yerr=e, fmt="o", color="k", ms=4, capsize=2,
                            label="measured (± SE)")
            else:
                ax.plot(u, meas[:, j], "o", color="k", ms=4, label="measured")
            for m, style in (("nominal", "--"), (d["extended"], "-")):
                c = per_distance(d["curves_deg"][m])
                lab = "nominal (eye 65 mm, first estimate)" if m == "nominal" else f"extended ({m})"
                ax.plot(u, c[:, j], style, lw=1.8, label=lab)
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.axhline(0, color="0.8", lw=0.8)
            ax.set_xlabel("distance, scene camera to target plane (mm)")
            ax.set_ylabel("offset, gaze − target (deg)")
            ax.set_title(f"{dev}: {comp}")
            if j == 0:
                ax.legend(fontsize=8)
    fig.suptitle(f"{Path(table.source).name}: measured offsets vs the forward model "
                 "(relative tables: each curve with its fitted constant)", fontsize=10)
    fig.tight_layout()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return path
