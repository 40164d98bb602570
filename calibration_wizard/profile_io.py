"""Build and save the wearer profile the plugin loads (``pupil_gazecorr.correction.profiles``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pupil_gazecorr.correction.profiles import Profile, save_profile


def _identity(model: Any) -> dict:
    ident = getattr(model, "identity", None)
    return ident() if callable(ident) else {"kind": "callable", "name": type(model).__name__}


def build(*, wearer: str, rho_rad: tuple[float, float], calnn: Any, cornn: Any, camera: Any,
          validation: dict, baseline_rho_rad: tuple[float, float], n_fixations: int,
          distances_mm: list[float], screen: Any = None, layout: Any = None) -> Profile:
    """A :class:`Profile` from a finished calibration.

    ``model`` is the CorNN that ρ is applied with (its hash is what the plugin checks),
    with the CalNN that produced ρ recorded beside it.
    """
    model = {**_identity(cornn), "calnn": _identity(calnn)}
    val = {"data": validation.get("data"), "split": validation.get("split"),
           "n_fixations": validation.get("n_fixations"),
           "mean_error_deg": validation.get("after_calnn_deg"),
           "sd_deg": validation.get("sd_after_calnn_deg"),
           "before_deg": validation.get("before_deg"),
           "baseline_deg": validation.get("after_baseline_deg"),
           "per_distance": validation.get("per_distance")}
    notes = (f"gazecorr-calibrate: Eq. 6 over {len(distances_mm)} distance(s) "
             f"{', '.join(f'{d:.0f}' for d in distances_mm)} mm; Eq. 1-2 offset for comparison "
             f"({baseline_rho_rad[0]:.6f}, {baseline_rho_rad[1]:.6f}) rad"
             + (f"; screen {screen.key} {screen.width_mm:.1f}x{screen.height_mm:.1f} mm "
                f"({screen.method})" if screen is not None else ""))
    return Profile(name=wearer, rho_rad=(float(rho_rad[0]), float(rho_rad[1])), method="calnn",
                   model=model, intrinsics_source=str(getattr(camera, "source", "unknown")),
                   validation=val, n_calibration_fixations=int(n_fixations), notes=notes)


def save(path: Path | None, **info: Any) -> Path:
    """Build the profile and write it atomically (``path`` None: the profile store)."""
    return save_profile(build(**info), path)
