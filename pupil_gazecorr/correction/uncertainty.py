"""The uncertainty of a corrected gaze sample, defined once.

``uncertainty_deg`` (the records' field, ``uncertainty [deg]`` in ``gaze_corrected.csv``)
is **a 2D radius**: the angle (paper Eq. 7, degrees) around the corrected gaze within which
the true target lies with probability :data:`COVERAGE` (68 %). It is

    R = sqrt(k(w)² · (q²(w) + c² · [J Σ Jᵀ(pixel, w) − V₀]₊) + c² · σ²_pose)

- ``q(w)``: the wearer's own *held-out* error radius: for a fitted geometry (the kinds of
  :data:`RESIDUAL_MEAN_SQUARE`) one constant, ``c² ·`` the mean square of the Eq. 7 errors
  on fixations the fit did not see (cross-validation); for the others the 68 % quantile of
  those errors (or the wizard's validation pass) per distance, as ``q² = a + b·w`` in
  ``w = 1000 / d`` (d the gaze point's distance, mm) — ``a + b·w + c·w²`` for the kinds of
  :data:`RESIDUAL_DEGREE` — held constant beyond the distances it was measured at
  (:class:`ErrorModel`);
- ``J Σ Jᵀ``: the fit's parameter covariance Σ (eye, gain, bias, field) propagated to the
  corrected direction at this gaze direction and distance, tabulated per pixel as
  ``A + B·w + C·w²`` (:func:`variance_tables`); ``V₀`` its mean over the fixations ``q``
  was measured on (``q`` already holds that much), so only where the calibration is
  extrapolated — far corners, distances it did not see — does the radius grow beyond ``q``;
- ``σ_pose``: the screen pose's depth uncertainty through the eye's parallax
  (:mod:`.planes`);
- ``k(w)`` (w clamped to :data:`K_W_RANGE`): the calibration of this kind of correction
  (:data:`KINDS`), fitted on *held-out simulated wearers* so that the coverage is
  :data:`COVERAGE` at every distance of the desk grid (``gazecorr-train prior``; the cohort
  prior carries it, with its provenance): held-out residuals from fewer fixations, and
  calibration targets more eccentric than the average sample, overstate the error more at
  near distances than far, and a correction's error need not follow ``q²``'s line in w (a
  network's error has its own shape over distance). ``k`` therefore runs through each
  calibration distance's own factor, linear in w between them and held beyond
  (:func:`calibrate_k`); files from before held a quadratic ``k₀ + k₁·(w − 1) + k₂·(w −
  1)²`` (a pair: k₂ = 0), still read; with it ``cornn+calnn`` covered 61 % at 65 cm and
  73 % at 1 m on its own calibration wearers;
- ``c`` = :func:`radius_factor`: the 68 % radius of an isotropic 2D Gaussian per unit of
  root total variance (1.0674), which turns variances into radii.

A correction without a fit (ρ alone, or CorNN without a profile) has no Σ: ``q(w)`` is the
profile's measured residual per distance (or, without a profile, the model card's, as
``c² ·`` its mean square). Older profiles (schema ≤ 2) have no error model: their numbers
(the fit's residual RMS, the validation's mean and SD) are read as a constant ``c² · ms``
with ``k`` of the prior (docs/plugin.md).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ..core.errors import FormatError, ProfileError
from ..core.validate import check_number

FloatArray = npt.NDArray[np.float64]

#: The probability the stated radius holds the true target.
COVERAGE = 0.68
#: The kinds of correction an error model can describe (the evaluation's method names).
KINDS = ("cornn", "cornn+calnn", "geometry", "geometry+field", "geometry+field+net",
         "geometry+cornn")
#: The distances (``w = 1000 / d``, 1/m) the covariance is tabulated at: 2 m, 80 cm, 40 cm.
TABLE_W = (0.5, 1.25, 2.5)
#: The covariance term is evaluated for w in this range (d from 20 cm to 10 m).
W_RANGE = (0.1, 5.0)
#: Pixel step of the coarse grid the covariance is evaluated on (then interpolated).
COARSE_STEP_PX = 32.0
#: The calibration factor's w is clamped to this range (the desk grid's 50–130 cm, and
#: a little beyond: d from 40 cm to 2 m).
K_W_RANGE = (0.5, 2.5)

#: A calibration factor: (k₀, k₁, k₂) of ``k(w) = k₀ + k₁·(w − 1) + k₂·(w − 1)²``, or
#: knots ``((w, k), …)`` (w increasing) that ``k(w)`` runs through, linear in w between them
#: and held beyond the ends (:func:`calibrate_k` on five or more well-sampled distances).
KFactor = tuple[float, float, float] | tuple[tuple[float, float], ...]
#: Fewest held-out errors per distance for :func:`calibrate_k` to pass ``k`` through each
#: distance's own quantile (its sampling error is then a few per cent).
KNOT_MIN_N = 200
#: Fewest distances for knots: with fewer, a quadratic through them is already exact.
KNOT_MIN_DISTANCES = 4
#: The degree in w of ``q²(w)`` per kind (default 1, a line; 2 needs four distances or
#: more, :func:`fit_residual`). ``cornn+calnn`` corrects the
#: wearer by an angular offset ρ alone: a wearer whose eye sits elsewhere than the training
#: wearer's keeps a parallax error linear in w about the distance ρ was fitted at, so its
#: square is quadratic in w. A line through it understates the ends of the calibrated range
#: and overstates its middle; ``k(w)`` then absorbed that shape at the calibration cohort's
#: eye spread and over-covered other cohorts (79 % at 130 cm on wearers whose eyes spread
#: by 4 mm, with knots fitted where they spread by 15 mm; docs/plugin.md#uncertainty).
RESIDUAL_DEGREE = {"cornn+calnn": 2}
#: The kinds whose ``q²`` is one constant per wearer, ``c² ·`` the mean square of the fit's
#: held-out errors (:func:`residual_curve`): a wearer fitted with a geometry (and field)
#: keeps no distance trend of their own that 7–9 held-out errors per distance can tell —
#: where the fit is extrapolated, its covariance term grows, and the cohort's shape over
#: distance is ``k(w)``'s. Per-distance quantiles of that few errors, and a line through
#: them, only add their sampling noise: on the wizard's budget (21 fixations at three
#: distances) the radius then tracked each wearer's error less well (correlation 0.75 / 0.86
#: / 0.89 over default-cohort seeds 0–2, 0.84 on Neon's; simulated) than the held-out mean
#: square itself does; this gives 0.83 / 0.83 / 0.95 and 0.93.
RESIDUAL_MEAN_SQUARE = ("geometry", "geometry+field", "geometry+field+net")
#: The largest ``q²`` (deg²) ``q²(w)`` may take within its measured range: no angular
#: error exceeds 180°.
MAX_Q2_DEG2 = 180.0 ** 2


def is_knots(k: Any) -> bool:
    """Whether ``k`` is a calibration through knots (not a quadratic)."""
    return isinstance(k, tuple) and len(k) > 0 and isinstance(k[0], tuple)


def as_k(value: Any, what: str = "k") -> KFactor:
    """A calibration factor from a number (k₁ = k₂ = 0), a pair (k₂ = 0: what files before
    the w² term hold), a triple, or knots (``{"w": […], "k": […]}``, as files hold them, or
    ``((w, k), …)``); ProfileError otherwise."""
    if isinstance(value, dict) or is_knots(value):
        try:
            w, kv = (value["w"], value["k"]) if isinstance(value, dict) else zip(*value)
            w, kv = list(w), list(kv)
        except (KeyError, TypeError, ValueError):
            raise ProfileError(f"uncertainty: {what} knots must be {{'w': [...], 'k': [...]}}, "
                               f"got {value!r}") from None
        if len(w) != len(kv) or len(w) < 2:
            raise ProfileError(f"uncertainty: {what} needs as many w as k, at least two")
        ws = [_num(x, f"{what}.w[{i}]", 0.01, 100.0) for i, x in enumerate(w)]
        if any(b <= a for a, b in zip(ws, ws[1:])):
            raise ProfileError(f"uncertainty: {what}.w must increase")
        return tuple((x, _num(y, f"{what}.k[{i}]", 0.01, 100.0)) for i, (x, y) in enumerate(zip(ws, kv)))
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        ks = [value, 0.0, 0.0]
    elif isinstance(value, (list, tuple)) and len(value) in (2, 3):
        ks = [*value, 0.0][:3]
    else:
        raise ProfileError(f"uncertainty: {what} must be a number, [k0, k1], [k0, k1, k2] or "
                           f"knots {{'w': [...], 'k': [...]}}, got {value!r}")
    return (_num(ks[0], f"{what}[0]", 0.01, 100.0), _num(ks[1], f"{what}[1]", -100.0, 100.0),
            _num(ks[2], f"{what}[2]", -100.0, 100.0))


def k_list(k: KFactor) -> list[float] | dict[str, list[float]]:
    """``k`` as a file holds it: a pair where k₂ = 0 (what older readers read), else all
    three; knots as ``{"w": […], "k": […]}``."""
    if is_knots(k):
        return {"w": [p[0] for p in k], "k": [p[1] for p in k]}  # type: ignore[index]
    return [k[0], k[1]] if k[2] == 0.0 else [k[0], k[1], k[2]]  # type: ignore[list-item]


def k_text(k: KFactor) -> str:
    """``k(w)`` in a line (logs, reports)."""
    if is_knots(k):
        return "k(w) through " + ", ".join(f"{p[1]:.3f} at w {p[0]:.2f}" for p in k)  # type: ignore[index]
    return f"k(w) = {k[0]:.3f} {k[1]:+.3f}·(w − 1) {k[2]:+.3f}·(w − 1)²"


def k_at(k: KFactor | tuple[float, float], w: npt.ArrayLike) -> FloatArray:
    """``k(w)``: the quadratic ``k₀ + k₁·(w − 1) + k₂·(w − 1)²`` (a pair: k₂ = 0) or the
    knots' piecewise line, w clamped to :data:`K_W_RANGE`, never below 0.05."""
    wc = np.clip(np.asarray(w, dtype=np.float64), *K_W_RANGE)
    if is_knots(k):
        kw = np.interp(wc, [p[0] for p in k], [p[1] for p in k])  # type: ignore[index]
        return np.maximum(kw, 0.05)
    wc = wc - 1.0
    k2 = k[2] if len(k) > 2 else 0.0
    return np.maximum(k[0] + (k[1] + k2 * wc) * wc, 0.05)


def radius_factor(coverage: float = COVERAGE) -> float:
    """The radius holding ``coverage`` of an isotropic 2D Gaussian error, per unit of the
    root of its total (2D) variance: sqrt(−2 ln(1 − coverage)) / √2 (1.0674 at 68 %)."""
    return math.sqrt(-2.0 * math.log(1.0 - coverage)) / math.sqrt(2.0)


def w_of(distance_mm: npt.ArrayLike) -> FloatArray:
    """``w = 1000 / d`` (1/m) of distances in mm."""
    return 1000.0 / np.asarray(distance_mm, dtype=np.float64)


def _num(v: Any, what: str, lo: float | None = None, hi: float | None = None) -> float:
    try:
        return check_number(v, f"uncertainty: {what}", lo, hi)
    except FormatError as exc:
        raise ProfileError(str(exc)) from None


@dataclass(frozen=True)
class ErrorModel:
    """How large a correction's error is, per sample: what the stated radius is made of.

    Attributes
    ----------
    kind : str
        Which correction it describes (:data:`KINDS`).
    per_distance : tuple of (distance_mm, q² deg², mean square deg², n)
        Per distance: the squared :data:`COVERAGE` quantile of the held-out (or
        validation) Eq. 7 errors, their mean square, and how many.
    residual_ab : (a, b)
        ``q²(w) = a + b·w + c·w²`` (deg²), fitted to ``per_distance`` (weights n); a NaN
        ``a`` means unknown (the radius is then NaN).
    w_measured : (lo, hi)
        The range of w it was measured over; ``q²`` is held constant beyond it.
    covariance_names, covariance : the fit's parameters (``WearerGeometry.parameters``
        names) and their posterior covariance (bias rad, gain, eye mm, field rad); empty
        for a correction without a fit.
    covariance_baseline_deg2 : float
        ``V₀``: the mean of ``J Σ Jᵀ`` (deg²) over the fixations ``q`` was measured on.
    k : (k₀, k₁, k₂) or None
        The calibration factor ``k(w)`` (None: not calibrated; then the prior's, else 1).
    coverage : float
        :data:`COVERAGE`.
    source : dict
        How it was measured (fixations, split) and where ``k`` came from.
    residual_c : float
        ``c`` of ``q²(w)`` (deg²·m²; 0: a line; :data:`RESIDUAL_DEGREE`).
    """

    kind: str
    per_distance: tuple[tuple[float, float, float, int], ...]
    residual_ab: tuple[float, float]
    w_measured: tuple[float, float]
    covariance_names: tuple[str, ...] = ()
    covariance: tuple[tuple[float, ...], ...] = ()
    covariance_baseline_deg2: float = 0.0
    k: KFactor | None = None
    coverage: float = COVERAGE
    source: dict = field(default_factory=dict)
    residual_c: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ProfileError(f"uncertainty: kind {self.kind!r} is not one of {', '.join(KINDS)}")
        a0 = self.residual_ab[0]
        # The coefficients of a curve through q² over a narrow range of w (the desk grid's
        # 0.77–2) can be large; what must be physical is the values it takes there.
        # NaN a: unknown (a model that states no error, e.g. a callable stand-in)
        a = a0 if isinstance(a0, float) and math.isnan(a0) else _num(a0, "residual a", -1e9, 1e9)
        b = _num(self.residual_ab[1], "residual b", -1e9, 1e9)
        c = _num(self.residual_c, "residual c", -1e9, 1e9)
        lo = _num(self.w_measured[0], "w_measured", 0.0, 1e3)
        hi = _num(self.w_measured[1], "w_measured", lo, 1e3)
        if math.isfinite(a):
            span = np.linspace(lo, hi, 33)
            top = float(np.max(a + (b + c * span) * span))
            if top > MAX_Q2_DEG2:
                raise ProfileError(f"uncertainty: q²(w) reaches {top:.4g} deg² within its "
                                   f"measured range, beyond {MAX_Q2_DEG2:g} (a 180° radius)")
        object.__setattr__(self, "residual_ab", (a, b))
        object.__setattr__(self, "residual_c", c)
        object.__setattr__(self, "w_measured", (lo, hi))
        object.__setattr__(self, "covariance_baseline_deg2",
                           _num(self.covariance_baseline_deg2, "covariance_baseline_deg2", 0.0, 1e4))
        if self.k is not None:
            object.__setattr__(self, "k", as_k(self.k))
        _num(self.coverage, "coverage", 0.01, 0.999)
        names = tuple(str(n) for n in self.covariance_names)
        cov = np.asarray(self.covariance, dtype=np.float64) if len(self.covariance) else np.zeros((0, 0))
        if cov.shape != (len(names), len(names)) or not np.all(np.isfinite(cov)):
            raise ProfileError(f"uncertainty: covariance must be {len(names)} × {len(names)} "
                               "finite numbers (one row per name)")
        object.__setattr__(self, "covariance_names", names)
        object.__setattr__(self, "covariance", tuple(tuple(map(float, r)) for r in cov))
        try:
            per = tuple((float(d), float(q2), float(ms), int(n)) for d, q2, ms, n in self.per_distance)
        except (TypeError, ValueError):
            raise ProfileError("uncertainty: per_distance rows need distance_mm, q2_deg2, "
                               "ms_deg2, n") from None
        object.__setattr__(self, "per_distance", per)

    @classmethod
    def from_errors(cls, kind: str, errors_deg: npt.ArrayLike, distance_mm: npt.ArrayLike, *,
                    covariance_names: Sequence[str] = (), covariance: npt.ArrayLike | None = None,
                    covariance_baseline_deg2: float = 0.0, k: KFactor | None = None,
                    source: dict | None = None, tolerance: float = 0.05,
                    degree: int | None = None) -> ErrorModel:
        """From held-out errors (deg, Eq. 7) and their distances: per distance group
        (distances within ``tolerance`` count as one) the squared :data:`COVERAGE`
        quantile and the mean square, then ``q²(w)`` of ``degree`` (default the kind's,
        :data:`RESIDUAL_DEGREE`) through them (:func:`fit_residual`); for the kinds of
        :data:`RESIDUAL_MEAN_SQUARE` (unless ``degree`` is given) one constant from their
        mean square (:func:`residual_curve`)."""
        groups = per_distance_rows(errors_deg, distance_mm, tolerance)
        cov = np.zeros((0, 0)) if covariance is None else np.asarray(covariance, dtype=np.float64)
        a, b, c = residual_curve(kind, groups, degree)
        return cls(kind, tuple(groups), (a, b), _w_range(groups),
                   tuple(covariance_names), tuple(map(tuple, cov)), covariance_baseline_deg2, k,
                   COVERAGE, dict(source or {}), c)

    @classmethod
    def from_mean_squares(cls, kind: str, groups: Sequence[tuple[float, float]], *,
                          k: KFactor | None = None, source: dict | None = None) -> ErrorModel:
        """From mean squares per distance ``[(distance_mm, ms_deg2), …]`` (a model card, an
        older profile), each read as a Gaussian's: ``q² = c² · ms``."""
        c2 = radius_factor() ** 2
        rows = tuple((float(d), c2 * float(ms), float(ms), 1) for d, ms in groups)
        a, b, _ = fit_residual(rows)
        return cls(kind, rows, (a, b), _w_range(rows), k=k, source=dict(source or {}))

    @classmethod
    def constant(cls, kind: str, ms_deg2: float, *, k: KFactor | None = None,
                 source: dict | None = None) -> ErrorModel:
        """A mean square that does not depend on distance (what an older profile or a
        model card without per-distance numbers says), read as a Gaussian's."""
        q2 = radius_factor() ** 2 * max(float(ms_deg2), 0.0) if math.isfinite(ms_deg2) else _nan()
        return cls(kind, (), (q2, 0.0), (0.0, 1e3), k=k, source=dict(source or {}))

    @property
    def has_covariance(self) -> bool:
        return len(self.covariance_names) > 0

    def q2(self, w: npt.ArrayLike) -> FloatArray:
        """``q²(w)`` (deg²), w clamped to the measured range, never below 0."""
        lo, hi = self.w_measured
        wc = np.clip(np.asarray(w, dtype=np.float64), lo, hi)
        a, b = self.residual_ab
        return np.maximum(a + (b + self.residual_c * wc) * wc, 0.0)

    def with_k(self, k: KFactor | None, provenance: Any = None) -> ErrorModel:
        src = dict(self.source)
        if provenance is not None:
            src["k_from"] = provenance
        return dataclasses.replace(self, k=k, source=src)

    def to_dict(self) -> dict[str, Any]:
        return {"definition": f"2D radius (deg) holding the true target with probability "
                              f"{self.coverage:g}: sqrt(k(w)²·(q²(w) + c²·[JΣJᵀ − V₀]₊) + "
                              "c²·σ_pose²), k(w) through knots {w, k} (linear in w, "
                              "held beyond) or k0 + k1·(w − 1) + k2·(w − 1)², w = 1000/d; "
                              "docs/plugin.md#uncertainty",
                "kind": self.kind, "coverage": self.coverage,
                "k": None if self.k is None else k_list(self.k),
                "per_distance": [{"distance_mm": d, "q2_deg2": q2, "radius_deg": math.sqrt(q2),
                                  "ms_deg2": ms, "rms_deg": math.sqrt(ms), "n": n}
                                 for d, q2, ms, n in self.per_distance],
                # [a, b] for a line (what readers before the w² term read), else [a, b, c]
                "residual_ab_deg2": (list(self.residual_ab) if self.residual_c == 0.0
                                     else [*self.residual_ab, self.residual_c]),
                "w_measured": list(self.w_measured),
                "covariance_names": list(self.covariance_names),
                "covariance": [list(r) for r in self.covariance],
                "covariance_baseline_deg2": self.covariance_baseline_deg2, "source": self.source}

    @classmethod
    def from_dict(cls, d: Any) -> ErrorModel:
        """A profile's ``uncertainty``."""
        if not isinstance(d, dict):
            raise ProfileError("uncertainty must be a JSON object")
        for key in ("kind", "residual_ab_deg2", "w_measured"):
            if key not in d:
                raise ProfileError(f"uncertainty lacks {key!r}")
        try:
            per = tuple((float(r["distance_mm"]), float(r["q2_deg2"]), float(r["ms_deg2"]),
                         int(r["n"])) for r in d.get("per_distance", []))
            ab = tuple(d["residual_ab_deg2"])
            wm = tuple(d["w_measured"])
            if len(ab) not in (2, 3) or len(wm) != 2:
                raise ValueError("residual_ab_deg2 needs two or three numbers (a, b[, c]) "
                                 "and w_measured two")
            src = d.get("source", {})
            if not isinstance(src, dict):
                raise ValueError("source must be a JSON object")
            return cls(str(d["kind"]), per, (ab[0], ab[1]), (wm[0], wm[1]),
                       tuple(d.get("covariance_names", ())),
                       tuple(map(tuple, d.get("covariance", ()))),
                       d.get("covariance_baseline_deg2", 0.0), d.get("k"),
                       float(d.get("coverage", COVERAGE)), src,
                       ab[2] if len(ab) == 3 else 0.0)
        except ProfileError:
            raise
        except (TypeError, ValueError, KeyError) as exc:
            raise ProfileError(f"uncertainty: {exc}") from None


#: The mean square of :func:`per_distance_rows` caps each error at this many times the
#: median of all of them: one fixation where the wearer looked away (a 100° error among
#: 0.4° ones) would otherwise set a wearer's radius alone (:data:`RESIDUAL_MEAN_SQUARE`).
#: For 2D Gaussian errors the cap (3.5 σ) binds once in about 500 errors.
MS_CAP_MEDIANS = 3.0


def per_distance_rows(errors_deg: npt.ArrayLike, distance_mm: npt.ArrayLike,
                      tolerance: float = 0.05) -> list[tuple[float, float, float, int]]:
    """``(distance_mm, q², mean square, n)`` per distance group of errors (deg): distances
    within ``tolerance`` count as one; ``q`` is the :data:`COVERAGE` quantile; the mean
    square is of the errors capped at :data:`MS_CAP_MEDIANS` times their overall median."""
    e = np.asarray(errors_deg, dtype=np.float64).reshape(-1)
    d = np.asarray(distance_mm, dtype=np.float64).reshape(-1)
    ok = np.isfinite(e) & np.isfinite(d) & (d > 0)
    e, d = e[ok], d[ok]
    groups: list[tuple[float, float, float, int]] = []
    if e.size:
        cap = MS_CAP_MEDIANS * float(np.median(np.abs(e)))
        order = np.argsort(d)
        ds, es = d[order], e[order]
        cut = np.flatnonzero(np.diff(ds) > tolerance * ds[1:]) + 1
        for gd, ge in zip(np.split(ds, cut), np.split(es, cut)):
            groups.append((float(np.mean(gd)), float(np.quantile(ge, COVERAGE)) ** 2,
                           float(np.mean(np.minimum(np.abs(ge), cap) ** 2)), int(ge.size)))
    return groups


def _nan() -> float:
    return float("nan")


def _w_range(groups: Sequence[tuple]) -> tuple[float, float]:
    if not groups:
        return (0.0, 1e3)
    w = [1000.0 / g[0] for g in groups]
    return (min(w), max(w))


def residual_curve(kind: str, groups: Sequence[tuple], degree: int | None = None
                   ) -> tuple[float, float, float]:
    """``(a, b, c)`` of ``q²(w)`` for ``kind`` from per-distance rows ``(distance_mm, q²,
    mean square, n)``: for :data:`RESIDUAL_MEAN_SQUARE`, ``a = c² ·`` the mean square over
    every row (weights n; ``c`` = :func:`radius_factor`), b = c = 0; otherwise (or with
    ``degree`` given) :func:`fit_residual` of the kind's :data:`RESIDUAL_DEGREE`."""
    if degree is None and kind in RESIDUAL_MEAN_SQUARE:
        if not groups:
            return (0.0, 0.0, 0.0)
        ms = np.array([float(g[2]) for g in groups])
        n = np.array([float(g[-1]) for g in groups])
        return (radius_factor() ** 2 * float(np.average(ms, weights=n)), 0.0, 0.0)
    return fit_residual(groups, RESIDUAL_DEGREE.get(kind, 1) if degree is None else degree)


def fit_residual(groups: Sequence[tuple], degree: int = 1) -> tuple[float, float, float]:
    """``(a, b, c)`` of ``q²(w) = a + b·w + c·w²`` through per-distance rows
    ``(distance_mm, q², …, n)`` (weights n). ``degree`` 2 needs four distances or more (a
    parabola through three would pass through each one's sampling noise: the wizard's
    validation has three fixations per distance) and falls back to a line where the curve
    would promise less than a quarter of the smallest measured value anywhere in the
    measured range; a line (c = 0) falls back the same way to a constant, as with one
    group."""
    if not groups:
        return (0.0, 0.0, 0.0)
    w = np.array([1000.0 / g[0] for g in groups])
    q2 = np.array([g[1] for g in groups])
    n = np.array([g[-1] for g in groups], dtype=np.float64)
    const = (float(np.average(q2, weights=n)), 0.0, 0.0)
    if len(groups) < 2 or np.ptp(w) < 1e-9:
        return const
    floor = 0.25 * float(q2.min())
    span = np.linspace(w.min(), w.max(), 33)
    distinct = np.unique(np.round(w, 9)).size
    for deg in range(min(degree, 2 if distinct >= 4 else 1), 0, -1):
        x = np.stack([w ** p for p in range(deg + 1)], 1) * np.sqrt(n)[:, None]
        coef = [*np.linalg.lstsq(x, q2 * np.sqrt(n), rcond=None)[0], 0.0, 0.0][:3]
        if float(np.min(coef[0] + (coef[1] + coef[2] * span) * span)) >= floor:
            return (float(coef[0]), float(coef[1]), float(coef[2]))
    return const


def radius(q2_deg2: npt.ArrayLike, k: KFactor | tuple[float, float], w: npt.ArrayLike,
           pose_sd_deg: npt.ArrayLike = 0.0, coverage: float = COVERAGE) -> FloatArray:
    """The stated radius (deg) from the model's squared radius (deg², before ``k``: ``q²``
    plus ``c²`` times the excess covariance term) at ``w`` and the pose's SD (deg)."""
    v = np.asarray(q2_deg2, dtype=np.float64)
    p = np.asarray(pose_sd_deg, dtype=np.float64)
    kw = k_at(k, w)
    return np.sqrt(kw * kw * v + radius_factor(coverage) ** 2 * p * p)


Corrector = Callable[[Mapping[str, float], FloatArray, FloatArray, Any], FloatArray]


def param_jacobian_var(correct: Corrector, base: Mapping[str, float], names: Sequence[str],
                       cov: npt.ArrayLike, xn: FloatArray, yn: FloatArray,
                       w: float | FloatArray) -> FloatArray:
    """``trace(J Σ Jᵀ)`` (deg²) at rays (xn, yn) on frontal planes at ``d = 1000 / w`` (one
    w, or one per ray): ``correct(params, xn, yn, d) → (N, 2)`` corrected angles (rad)
    with the parameters changed (:func:`.geometry.perturbed_corrector`); J by central
    differences (steps of 0.1 SD)."""
    c = np.asarray(cov, dtype=np.float64)
    d = 1000.0 / np.asarray(w, dtype=np.float64)
    jac = np.empty((len(names), xn.size, 2))
    sd = np.sqrt(np.clip(np.diag(c), 0.0, None))
    for k, nm in enumerate(names):
        h = max(0.1 * sd[k], 1e-9)
        up = correct({**base, nm: base[nm] + h}, xn, yn, d)
        dn = correct({**base, nm: base[nm] - h}, xn, yn, d)
        jac[k] = (up - dn) / (2 * h)
    jac = np.degrees(jac)
    # per axis: J_a Σ J_aᵀ, summed over both axes
    return np.einsum("kna,kl,lna->n", jac, c, jac)


def variance_tables(correct: Corrector, base: Mapping[str, float], model: ErrorModel,
                    lens_xy: Sequence[FloatArray], shape: tuple[int, int], step_px: float
                    ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The covariance term ``J Σ Jᵀ = A + B·w + C·w²`` (deg²) per pixel of a lens table.

    ``lens_xy`` are the table's flat normalised x and y (``LensTable.flat``), ``shape``
    its (rows, cols), ``step_px`` its step. Σ is propagated exactly (numerically) on a
    coarse sub-grid of the table (every ``COARSE_STEP_PX``) at the three distances of
    :data:`TABLE_W`, a quadratic in w is put through them, and the coefficients are
    interpolated bilinearly onto the table's grid. Zeros for a model without covariance.
    """
    rows, cols = shape
    if not model.has_covariance:
        z = np.zeros(rows * cols)
        return z, z, z
    every = max(int(round(COARSE_STEP_PX / step_px)), 1)
    ri = np.unique(np.r_[np.arange(0, rows, every), rows - 1])
    ci = np.unique(np.r_[np.arange(0, cols, every), cols - 1])
    rr, cc = np.meshgrid(ri, ci, indexing="ij")
    flat = (rr * cols + cc).ravel()
    xn, yn = lens_xy[0][flat], lens_xy[1][flat]
    names = model.covariance_names
    cov = np.asarray(model.covariance)
    vals = np.stack([param_jacobian_var(correct, base, names, cov, xn, yn, w) for w in TABLE_W])
    w = np.asarray(TABLE_W)
    vander = np.stack([np.ones(3), w, w * w], 1)
    coef = np.linalg.solve(vander, vals)          # (3, nodes): A, B, C
    out = []
    for c in coef:
        grid = c.reshape(len(ri), len(ci))
        out.append(_upsample(grid, ri, ci, rows, cols).ravel())
    return out[0], out[1], out[2]


def _upsample(grid: FloatArray, ri: FloatArray, ci: FloatArray, rows: int, cols: int) -> FloatArray:
    """Bilinear interpolation of values at (ri × ci) nodes onto every row and column."""
    r = np.arange(rows, dtype=np.float64)
    c = np.arange(cols, dtype=np.float64)
    # along columns, then rows (separable)
    tmp = np.stack([np.interp(c, ci, row) for row in grid])          # (len(ri), cols)
    return np.stack([np.interp(r, ri, tmp[:, j]) for j in range(cols)], 1)


def calibrate_k(errors_deg: npt.ArrayLike, radius_k1_deg: npt.ArrayLike,
                distance_mm: npt.ArrayLike, coverage: float = COVERAGE,
                tolerance: float = 0.05) -> KFactor:
    """The calibration ``k(w)`` that makes the stated radius hold ``coverage`` of
    ``errors`` at each distance (held-out wearers, no pose term): per distance group the
    ``coverage`` quantile of error / radius at k = 1; with :data:`KNOT_MIN_DISTANCES` or
    more groups of :data:`KNOT_MIN_N` errors each, knots through them (a correction's error
    need not follow any low-order curve over distance: a quadratic through the desk grid's
    five left ``cornn+calnn`` at 61 % at 65 cm and 73 % at 1 m); otherwise a quadratic in
    ``w − 1`` through them (weights: the group sizes; w clamped to :data:`K_W_RANGE`); two
    distances: a line; one: a constant."""
    e = np.asarray(errors_deg, dtype=np.float64).reshape(-1)
    r = np.asarray(radius_k1_deg, dtype=np.float64).reshape(-1)
    d = np.asarray(distance_mm, dtype=np.float64).reshape(-1)
    ok = np.isfinite(e) & np.isfinite(r) & (r > 0) & np.isfinite(d) & (d > 0)
    if not ok.any():
        raise ValueError("calibrate_k: no finite error with a positive radius")
    ratio, d = e[ok] / r[ok], d[ok]
    order = np.argsort(d)
    ds, rs = d[order], ratio[order]
    cut = np.flatnonzero(np.diff(ds) > tolerance * ds[1:]) + 1
    w, kq, n = [], [], []
    for gd, gr in zip(np.split(ds, cut), np.split(rs, cut)):
        w.append(float(np.clip(1000.0 / np.mean(gd), *K_W_RANGE)))
        kq.append(float(np.quantile(gr, coverage)))
        n.append(gr.size)
    wu = np.unique(np.round(w, 9))
    if wu.size < 2:
        return (float(np.quantile(rs, coverage)), 0.0, 0.0)
    if wu.size == len(w) and wu.size >= KNOT_MIN_DISTANCES and min(n) >= KNOT_MIN_N:
        return tuple(sorted((wi, max(ki, 0.05)) for wi, ki in zip(w, kq)))
    deg = 2 if wu.size >= 3 else 1
    x = np.stack([(np.asarray(w) - 1.0) ** p for p in range(deg + 1)], 1) * np.sqrt(n)[:, None]
    c = np.linalg.lstsq(x, np.asarray(kq) * np.sqrt(n), rcond=None)[0]
    return (float(c[0]), float(c[1]), float(c[2]) if deg == 2 else 0.0)
