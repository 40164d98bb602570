"""Sample-level gaze noise: the simulator's model against real gaze during fixations.

The simulator draws every gaze sample's error i.i.d. Gaussian (isotropic, RMS
``Wearer.noise_deg``). Real Pupil Invisible gaze during a fixation does not look like that:
consecutive samples are almost equal and the error wanders slowly (sample-to-sample RMS is
a small fraction of the SD, where i.i.d. noise gives RMS-S2S/SD = √2). The extended model
is, per axis θ, φ, an Ornstein–Uhlenbeck process (SD ``sigma_ou``, time constant ``tau``:
the slow wander of fixational drift and the gaze estimator's temporal smoothing) plus white
noise (SD ``sigma_white``: the per-frame jitter); its likelihood is exact for the device's
irregular sample times (covariance σ²_ou·exp(−|Δt|/τ) + σ²_white·δ, fixation mean profiled
out by generalised least squares) and costs O(samples): OU is Markov, so the covariance
factors into tridiagonal matrices (see :func:`_loglik_ou_white`).

:func:`noise_study` fits the models to a Pupil Cloud export and measures them on held-out
fixations; :data:`INVISIBLE_NOISE` holds the fit to the real recording in
``shared/data/pupil-invisible-export`` (the package never reads that folder at run time);
:func:`sample_fixation_noise` draws the extended noise for the simulator.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy import optimize, special
from scipy.linalg import cho_solve_banded, cholesky_banded

from ..core.camera import CameraModel
from ..core.errors import FormatError

FloatArray = npt.NDArray[np.float64]

#: Fixations shorter than this many samples say little about temporal structure.
MIN_SAMPLES = 20


class NoiseModel(NamedTuple):
    """Per-axis (θ, φ) sample noise: OU + white (degrees, seconds).

    ``sigma_ou = (0, 0)`` is the simulator's i.i.d. model.
    """

    sigma_white_deg: tuple[float, float]
    sigma_ou_deg: tuple[float, float]
    tau_s: tuple[float, float]

    def scaled(self, factor: float) -> NoiseModel:
        """The same temporal structure with every SD multiplied by ``factor``."""
        return NoiseModel(tuple(factor * s for s in self.sigma_white_deg),
                          tuple(factor * s for s in self.sigma_ou_deg), self.tau_s)


#: Fitted to the 14 fixations with ≥ 20 samples (3,139 samples, 200 Hz) of the real Pupil
#: Invisible recording in shared/data/pupil-invisible-export (tests/diagnose/test_noise.py
#: re-fits and checks). The white part fits to 0 (its bound): at 200 Hz the device's gaze is
#: smooth, its sample-to-sample steps are those of the OU wander itself.
INVISIBLE_NOISE = NoiseModel((0.0, 0.0), (0.5845, 1.006), (1.081, 6.053))


# --- reading a Pupil Cloud export ----------------------------------------------------------
def read_fixation_samples(folder: str | Path) -> list[tuple[FloatArray, FloatArray]]:
    """Gaze samples inside each fixation of an export: [(t_s (n,), θφ_deg (n, 2))].

    θ, φ are the camera angles of the gaze ray (the unit's ``scene_camera.json`` if present,
    else the default Invisible camera); samples during blinks or not worn are dropped.
    """
    folder = Path(folder)
    path = folder / "gaze.csv"
    try:
        g = pd.read_csv(path)
    except FileNotFoundError:
        raise
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not a readable CSV file ({exc})") from exc
    need = ["timestamp [ns]", "gaze x [px]", "gaze y [px]", "fixation id"]
    missing = [c for c in need if c not in g.columns]
    if missing:
        raise FormatError(f"{path}: missing column(s) {', '.join(map(repr, missing))}")
    for c in need[:3]:
        vals = pd.to_numeric(g[c], errors="coerce")
        bad = np.flatnonzero(vals.isna().to_numpy())
        if bad.size:
            raise FormatError(f"{path}: row {bad[0] + 1} (line {bad[0] + 2}), column '{c}': "
                              f"{g[c].iloc[bad[0]]!r} is not a number")
    cam_path = folder / "scene_camera.json"
    cam = (CameraModel.from_scene_camera_json(cam_path) if cam_path.is_file()
           else CameraModel.invisible_default())
    keep = g["fixation id"].notna().to_numpy().copy()
    if "blink id" in g.columns:
        keep &= g["blink id"].isna().to_numpy()
    if "worn" in g.columns:
        keep &= pd.to_numeric(g["worn"], errors="coerce").fillna(0).to_numpy() > 0.5
    g = g.loc[keep]
    rays = cam.pixels_to_rays(g[["gaze x [px]", "gaze y [px]"]].to_numpy(np.float64))
    ang = np.degrees(np.stack([np.arctan2(rays[:, 0], rays[:, 2]),
                               np.arctan2(rays[:, 1], rays[:, 2])], axis=1))
    t = g["timestamp [ns]"].to_numpy(np.int64)
    out = []
    for _, idx in g.groupby("fixation id", sort=True).indices.items():
        order = idx[np.argsort(t[idx])]
        if order.size >= MIN_SAMPLES:
            out.append(((t[order] - t[order[0]]) / 1e9, ang[order]))
    return out


# --- likelihoods ---------------------------------------------------------------------------
class _Packed(NamedTuple):
    """One axis of a set of fixations laid end to end: every likelihood is then one
    vectorised pass over all samples (no Python loop over fixations or samples)."""

    x: FloatArray                    # (N,) degrees
    dt: FloatArray                   # (N,) s since the fixation's previous sample; inf at its first
    starts: npt.NDArray[np.intp]     # (F,) index of each fixation's first sample
    counts: FloatArray               # (F,) samples per fixation
    med_resid: FloatArray            # (N,) x minus its fixation's median (the Student-t model)


def _pack(fix: list[tuple[FloatArray, FloatArray]], axis: int) -> _Packed:
    counts = np.array([t.size for t, _ in fix])
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
    x = np.concatenate([xs[:, axis] for _, xs in fix])
    # inf at a fixation's start makes its AR coefficient 0: fixations are independent, each
    # starts stationary. Repeated timestamps would make the OU precision infinite; 1 ns is
    # far below any real step (≥ 90 µs in the Invisible export).
    dt = np.concatenate([np.concatenate([[np.inf], np.maximum(np.diff(t), 1e-9)])
                         for t, _ in fix])
    med = np.concatenate([xs[:, axis] - np.median(xs[:, axis]) for _, xs in fix])
    return _Packed(x, dt, starts, counts.astype(np.float64), med)


def _loglik_white(p: _Packed, s_w: float) -> float:
    """i.i.d. Gaussian log-likelihood, fixation mean profiled out (its GLS mean is the mean)."""
    mean = np.add.reduceat(p.x, p.starts) / p.counts
    ss = float(np.sum((p.x - np.repeat(mean, p.counts.astype(np.intp))) ** 2))
    return -0.5 * (ss / s_w ** 2 + p.x.size * np.log(2 * np.pi * s_w ** 2))


def _loglik_ou_white(p: _Packed, s_ou: float, tau: float, s_w: float) -> float:
    """Exact Gaussian log-likelihood of OU (SD ``s_ou``, time constant ``tau``) + white (SD
    ``s_w``) at the irregular sample times, each fixation's mean profiled out (GLS).

    The covariance is C = s_ou²·R + s_w²·I with R_ij = exp(−|t_i − t_j|/τ). OU is Markov, so
    R⁻¹ = Q is tridiagonal (Q = LᵀD⁻¹L, L unit lower bidiagonal with −a_i = −e^{−Δt_i/τ},
    D = diag(1 − a_i²)) and C = R·M with M = s_ou²·I + s_w²·Q tridiagonal too: C⁻¹v = M⁻¹(Qv)
    and log det C = Σ log(1 − a_i²) + log det M, one banded Cholesky of all samples.
    """
    a = np.exp(-p.dt / tau)
    d = -np.expm1(-2.0 * p.dt / tau)           # 1 − a², accurate for Δt ≪ τ
    ad = a / d
    q = 1.0 / d
    q[:-1] += a[1:] * ad[1:]
    e = -ad[1:]                                # Q[i, i+1]; 0 across fixation boundaries
    v = np.stack([p.x, np.ones_like(p.x)], axis=1)
    qv = q[:, None] * v
    qv[:-1] += e[:, None] * v[1:]
    qv[1:] += e[:, None] * v[:-1]
    ab = np.empty((2, p.x.size))
    ab[0, 0] = 0.0
    ab[0, 1:] = s_w ** 2 * e
    ab[1] = s_ou ** 2 + s_w ** 2 * q
    cb = cholesky_banded(ab, lower=False, check_finite=False)
    civ = cho_solve_banded((cb, False), qv, check_finite=False)
    one_c1 = np.add.reduceat(civ[:, 1], p.starts)         # 1ᵀC⁻¹1 per fixation
    x_c1 = np.add.reduceat(p.x * civ[:, 1], p.starts)     # xᵀC⁻¹1
    x_cx = np.add.reduceat(p.x * civ[:, 0], p.starts)     # xᵀC⁻¹x
    quad = float(np.sum(x_cx - x_c1 ** 2 / one_c1))       # (x − μ̂)ᵀC⁻¹(x − μ̂)
    logdet = float(np.sum(np.log(d)) + 2.0 * np.sum(np.log(cb[1])))
    return -0.5 * (quad + logdet + p.x.size * np.log(2 * np.pi))


def _loglik_student_t(p: _Packed, scale: float, nu: float) -> float:
    """i.i.d. Student-t log-likelihood of the residuals from each fixation's median."""
    n = p.x.size
    return float(n * (special.gammaln((nu + 1) / 2) - special.gammaln(nu / 2)
                      - 0.5 * np.log(nu * np.pi) - np.log(scale))
                 - (nu + 1) / 2 * np.sum(np.log1p((p.med_resid / scale) ** 2 / nu)))


def _packed_loglik(p: _Packed, kind: str, params: npt.ArrayLike) -> float:
    q = np.asarray(params, dtype=np.float64)
    if kind == "white":
        return _loglik_white(p, q[0])
    if kind == "ou_white":
        return _loglik_ou_white(p, q[0], q[1], q[2])
    if kind == "student_t":
        return _loglik_student_t(p, q[0], q[1])
    raise ValueError(f"unknown noise model {kind!r} (white, ou_white, student_t)")


def _axis_loglik(fix: list[tuple[FloatArray, FloatArray]], axis: int, kind: str,
                 p: npt.ArrayLike) -> float:
    return _packed_loglik(_pack(fix, axis), kind, p)


#: ν is capped: beyond it Student-t is Gaussian for every purpose here.
_MAX_NU = 200.0


def _fit_packed(p: _Packed, kind: str) -> FloatArray:
    """Maximum-likelihood parameters of one model on one packed axis.

    White has a closed form. The others: L-BFGS-B (central-difference gradients, cheap with
    the O(N) likelihoods) on log σ, log τ, log ν, started from moments; σ_white is fitted
    as σ²_white ≥ 0, since at 200 Hz its optimum is 0.
    """
    n = p.x.size
    mean = np.add.reduceat(p.x, p.starts) / p.counts
    r = p.x - np.repeat(mean, p.counts.astype(np.intp))
    sd = float(np.sqrt(np.mean(r ** 2)))
    if kind == "white":
        return np.array([sd])
    if kind == "ou_white":
        inner = np.isfinite(p.dt)
        step = np.diff(p.x)[inner[1:]]
        rho = np.sum(r[1:][inner[1:]] * r[:-1][inner[1:]]) / np.sum(r ** 2)
        tau0 = -np.median(p.dt[inner]) / np.log(np.clip(rho, 1e-3, 1 - 1e-6))
        # σ_white enters as its variance (over the SD²): the likelihood is even in σ_white,
        # so at σ_white = 0 its derivative vanishes and a bound there would trap the fit.
        x0 = np.array([np.log(sd), np.log(tau0), 0.25 * np.mean(step ** 2) / 2 / sd ** 2])
        bounds = [(np.log(sd) - 12, np.log(sd) + 12), (np.log(1e-4), np.log(1e4)), (0.0, 100.0)]

        def unpack(z: FloatArray) -> list[float]:
            return [np.exp(z[0]), np.exp(z[1]), sd * np.sqrt(z[2])]
    elif kind == "student_t":
        s0 = max(float(np.median(np.abs(p.med_resid))), 1e-6 * sd, 1e-12)
        x0 = np.array([np.log(s0), np.log(4.0)])
        bounds = [(np.log(s0) - 12, np.log(s0) + 12), (np.log(0.05), np.log(_MAX_NU))]

        def unpack(z: FloatArray) -> list[float]:
            return [np.exp(z[0]), np.exp(z[1])]
    else:
        raise ValueError(f"unknown noise model {kind!r} (white, ou_white, student_t)")

    def nll(z: FloatArray) -> float:
        # per sample, so the tolerances below mean the same for any amount of data
        try:
            v = -_packed_loglik(p, kind, unpack(z)) / n
        except np.linalg.LinAlgError:
            return 1e12
        return v if np.isfinite(v) else 1e12

    res = optimize.minimize(nll, x0, method="L-BFGS-B", jac="3-point", bounds=bounds,
                            options={"ftol": 1e-13, "gtol": 1e-9, "maxiter": 2000})
    return np.array(unpack(res.x))


def fit_axis(fix: list[tuple[FloatArray, FloatArray]], axis: int, kind: str) -> FloatArray:
    """Maximum-likelihood parameters of one noise model on one axis.

    ``kind``: ``"white"`` → [σ], ``"ou_white"`` → [σ_ou, τ, σ_white], ``"student_t"`` →
    [scale, ν] (degrees, seconds).
    """
    return _fit_packed(_pack(fix, axis), kind)


def _isotropic_white(fix: list[tuple[FloatArray, FloatArray]]) -> float:
    # The simulator's model: one σ for both axes, per-fixation mean removed.
    ss = sum(float(np.sum((x - x.mean(axis=0)) ** 2)) for _, x in fix)
    n = sum(2 * (x.shape[0] - 1) for _, x in fix)
    return float(np.sqrt(ss / n))


# --- precision statistics -------------------------------------------------------------------
def precision_stats(fix: list[tuple[FloatArray, FloatArray]]) -> dict[str, float]:
    """Median over fixations of SD, RMS-S2S (both 2-D, degrees) and their ratio."""
    sd, s2s = [], []
    for _, x in fix:
        d = x - x.mean(axis=0)
        sd.append(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))
        s2s.append(np.sqrt(np.mean(np.sum(np.diff(x, axis=0) ** 2, axis=1))))
    sd, s2s = np.asarray(sd), np.asarray(s2s)
    return {"sd_deg": float(np.median(sd)), "rms_s2s_deg": float(np.median(s2s)),
            "ratio": float(np.median(s2s / sd))}


# --- simulation ----------------------------------------------------------------------------
def ou_sample(t_s: npt.ArrayLike, sigma: float, tau: float, rng: np.random.Generator
              ) -> FloatArray:
    """A stationary OU path (SD ``sigma``, time constant ``tau``) at sorted times ``t_s``.

    Exact for irregular sampling: x_i = a_i x_{i−1} + σ√(1−a_i²) ε_i, a_i = exp(−Δt_i/τ),
    solved in closed form blockwise (x_i = e^{−t_i/τ} Σ_{j≤i} e^{t_j/τ} b_j ε_j), so there is
    no per-sample Python loop; blocks keep the exponentials in range.
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    out = np.zeros(t.size)
    if t.size == 0 or sigma <= 0:
        return out
    eps = rng.standard_normal(t.size)
    span = 30.0 * tau  # e^30 is far inside float range
    start, prev_x, prev_t = 0, None, None
    while start < t.size:
        stop = int(np.searchsorted(t, t[start] + span, side="right"))
        tb = t[start:stop] - t[start]
        eb = eps[start:stop].copy()
        b = np.empty_like(tb)
        if prev_x is None:
            b[0] = sigma  # stationary start
        else:
            a0 = np.exp(-(t[start] - prev_t) / tau)
            b[0] = sigma * np.sqrt(1 - a0 ** 2)
            eb[0] = (a0 * prev_x + b[0] * eb[0]) / b[0] if b[0] > 0 else 0.0
        a = np.exp(-np.diff(tb) / tau)
        b[1:] = sigma * np.sqrt(np.maximum(1 - a ** 2, 0.0))
        xb = np.exp(-tb / tau) * np.cumsum(np.exp(tb / tau) * b * eb)
        out[start:stop] = xb
        prev_x, prev_t = xb[-1], t[stop - 1]
        start = stop
    return out


def sample_fixation_noise(t_s: npt.ArrayLike, rng: np.random.Generator,
                          model: NoiseModel = INVISIBLE_NOISE) -> FloatArray:
    """Noise (N, 2) θ, φ in degrees for one fixation's sample times (seconds, sorted).

    The simulator adds this to a fixation's gaze angles instead of i.i.d. per-sample noise;
    ``model.scaled(f)`` changes its size for another wearer, keeping its time structure.
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    out = np.empty((t.size, 2))
    for a in range(2):
        out[:, a] = (ou_sample(t, model.sigma_ou_deg[a], model.tau_s[a], rng)
                     + rng.normal(0.0, model.sigma_white_deg[a], t.size))
    return out


# --- the study ----------------------------------------------------------------------------
_KINDS = ("white", "ou_white", "student_t")


def _fit_all(fix) -> dict[str, list[FloatArray]]:
    packed = [_pack(fix, a) for a in range(2)]
    return {k: [_fit_packed(packed[a], k) for a in range(2)] for k in _KINDS}


def _loglik_all(fix, params: dict, iso_sigma: float) -> dict[str, float]:
    packed = [_pack(fix, a) for a in range(2)]
    out = {"simulator": sum(_loglik_white(p, iso_sigma) for p in packed)}
    for k, ps in params.items():
        out[k] = sum(_packed_loglik(packed[a], k, ps[a]) for a in range(2))
    return out


def noise_study(folder: str | Path, seed: int = 0, n_sim: int = 20) -> dict:
    """Compare noise models on a Pupil Cloud export's fixations.

    Held-out: fixations split by id (odd/even), each half fitted and scored on the other;
    log-likelihood per sample in nats (mean profiled out per fixation for every model).
    Precision statistics: measured vs simulated with each model at the same sample times.
    """
    fix = read_fixation_samples(folder)
    if len(fix) < 4:
        raise FormatError(f"{folder}: only {len(fix)} fixations with ≥ {MIN_SAMPLES} samples; "
                          "the noise study needs at least 4")
    halves = [fix[0::2], fix[1::2]]
    held = {}
    n_held = 0
    for train, test in ((halves[0], halves[1]), (halves[1], halves[0])):
        p = _fit_all(train)
        ll = _loglik_all(test, p, _isotropic_white(train))
        for k, v in ll.items():
            held[k] = held.get(k, 0.0) + v
        n_held += sum(2 * x.shape[0] for _, x in test)
    full = _fit_all(fix)
    iso = _isotropic_white(fix)
    ou = NoiseModel(tuple(float(full["ou_white"][a][2]) for a in range(2)),
                    tuple(float(full["ou_white"][a][0]) for a in range(2)),
                    tuple(float(full["ou_white"][a][1]) for a in range(2)))
    rng = np.random.default_rng(seed)
    sims = {"simulator": NoiseModel((iso, iso), (0.0, 0.0), (1.0, 1.0)), "ou_white": ou}
    precision = {"measured": precision_stats(fix)}
    for name, m in sims.items():
        reps = [precision_stats([(t, sample_fixation_noise(t, rng, m)) for t, _ in fix])
                for _ in range(n_sim)]
        precision[name] = {k: float(np.mean([r[k] for r in reps])) for k in reps[0]}
    per_sample = {k: v / n_held for k, v in held.items()}
    return {
        "data": {"source": str(folder), "n_fixations": len(fix),
                 "n_samples": int(sum(x.shape[0] for _, x in fix)),
                 "split": "fixations by id, odd/even, each half fitted and scored on the other"},
        "heldout_loglik_per_sample": per_sample,
        "heldout_gain_nats_per_sample": {k: v - per_sample["simulator"]
                                         for k, v in per_sample.items()},
        "precision": precision,
        "fitted": {"simulator_sigma_deg": iso,
                   "ou_white": ou._asdict(),
                   "student_t": {"scale_deg": [float(full["student_t"][a][0]) for a in range(2)],
                                 "nu": [float(full["student_t"][a][1]) for a in range(2)]},
                   "white_aniso_deg": [float(full["white"][a][0]) for a in range(2)]},
        "lag1_autocorrelation": _lag1(fix),
    }


def _lag1(fix) -> list[float]:
    num = np.zeros(2)
    den = np.zeros(2)
    for _, x in fix:
        d = x - x.mean(axis=0)
        num += np.sum(d[1:] * d[:-1], axis=0)
        den += np.sum(d * d, axis=0)
    return (num / den).tolist()


def write_noise_figure(folder: str | Path, path: str | Path, model: NoiseModel = INVISIBLE_NOISE,
                       seed: int = 0) -> Path:
    """PNG: the longest measured fixations' θ, φ traces beside i.i.d. and OU + white noise
    simulated at the same sample times (same SD as measured), written atomically."""
    import matplotlib

    from ..core.atomic import atomic_open

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fix = sorted(read_fixation_samples(folder), key=lambda f: -f[0].size)[:3]
    rng = np.random.default_rng(seed)
    fig, axes = plt.subplots(len(fix), 3, figsize=(12, 2.6 * len(fix)), sharey="row",
                             squeeze=False)
    for i, (t, x) in enumerate(fix):
        d = x - x.mean(axis=0)
        sd = d.std(axis=0)
        iid = rng.normal(0.0, 1.0, d.shape) * sd
        ou = sample_fixation_noise(t, rng, model)
        ou = (ou - ou.mean(axis=0)) / np.maximum(ou.std(axis=0), 1e-12) * sd
        for j, (label, y) in enumerate((("measured", d), ("simulator: i.i.d. Gaussian", iid),
                                        ("extended: OU + white", ou))):
            ax = axes[i, j]
            ax.plot(t * 1e3, y[:, 0], lw=0.8, label="θ")
            ax.plot(t * 1e3, y[:, 1], lw=0.8, label="φ")
            st = precision_stats([(t, y)])
            ax.set_title(f"{label}\nRMS-S2S/SD = {st['ratio']:.2f}", fontsize=9)
            ax.set_xlabel("time in fixation (ms)")
        axes[i, 0].set_ylabel("deviation from\nfixation mean (deg)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Gaze during fixations (real Pupil Invisible, 200 Hz) vs simulated noise "
                 "with the same SD")
    fig.tight_layout()
    out = Path(path)
    try:
        with atomic_open(out, "wb") as fh:
            fig.savefig(fh, format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out
