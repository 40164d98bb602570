"""The device registry: what each kind of glasses is, geometrically, and where each number
comes from.

The forward model (:mod:`pupil_gazecorr.sim.model`), the CorPara baseline, training and the
correction's uncertainty estimate start from these; a measured or fitted geometry for one
wearer replaces them where one is known. Camera frame (docs/architecture.md): x right,
y down, z forward, millimetres, origin at the scene camera's centre.

The measured numbers are fits (``gazecorr diagnose``, ``diagnose.table_fit``) to the
walking-task aggregates of Niehorster, Pettenella, Marano, Carminati, Merigo & Nyström
(submitted), "Parallax Error in Commercial Wearable Eye Trackers: Effects of Viewing
Distance on Gaze Accuracy" (materials: github.com/dcnieho/NiehorsteretalParallaxTest);
docs/real-data.md shows the fits. The package never reads that data at run time: the
numbers are copied here, and ``tests/diagnose/test_table_fit.py`` re-fits and checks them.

``NOMINAL_EYE_MM``, ``NOMINAL_Z0_MM`` and ``PARALLAX_BASELINE_MM`` stay as module constants:
they are Pupil Invisible's entry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:   # only for the annotation: camera imports nothing from here
    from .camera import CameraModel

#: The first Pupil Invisible estimate of the cyclopean eye, mm (DESIGN §5), before any
#: measurement: kept as the "nominal" reference that diagnose reports beside its fits.
FIRST_ESTIMATE_EYE_MM: tuple[float, float, float] = (65.0, 5.0, -25.0)

#: The prior implicit depth, mm (DESIGN §5: "right at one depth, ~1.5–2 m").
PRIOR_Z0_MM: float = 2000.0

#: The eye's depth behind the scene camera, mm, where a table cannot tell it (DESIGN §5).
PRIOR_EYE_Z_MM: float = -25.0

#: Sharpness k of the near-depth limit's soft maximum (z^k + near^k)^(1/k): part of the
#: effect's definition (``sim.effects`` ``near_depth``), not fitted.
NEAR_SHARPNESS: float = 8.0

CITATION = ("Niehorster, Pettenella, Marano, Carminati, Merigo & Nyström (submitted), "
            "Parallax Error in Commercial Wearable Eye Trackers: Effects of Viewing Distance "
            "on Gaze Accuracy; materials github.com/dcnieho/NiehorsteretalParallaxTest")

#: A typical Neon scene camera (1600 × 1200), as a unit's ``calibration.bin`` states it.
NEON_CAMERA_MATRIX = ((888.41, 0.0, 805.10), (0.0, 888.36, 618.64), (0.0, 0.0, 1.0))
NEON_DIST_COEFS = (-0.13019, 0.10850, 7.66e-05, -1.986e-04, 3.54e-05, 0.16973, 0.05219,
                   0.02493)


@dataclass(frozen=True)
class DeviceSpec:
    """One kind of glasses.

    Attributes
    ----------
    name : ``"invisible"`` or ``"neon"``.
    eye_mm : cyclopean eye in the scene-camera frame, mm.
    z0_mm : implicit depth, mm: the device's gaze mapping is right at z = Z0.
    near_mm : nearest depth the gaze estimate converges to, mm (0: none).
    intrinsics : where the default scene-camera intrinsics come from.
    provenance : for each number above (``eye_mm``, ``z0_mm``, ``near_mm``), its source:
        which data, which fit, and whether the data could tell it at all.
    hardware_version : what the realtime API's ``Hardware.version`` says for it.
    """

    name: str
    eye_mm: tuple[float, float, float]
    z0_mm: float
    near_mm: float
    intrinsics: str
    provenance: dict[str, str] = field(default_factory=dict)
    hardware_version: str = ""

    def default_camera(self) -> CameraModel:
        """The default scene camera of this kind (a unit's own file is better)."""
        import numpy as np

        from .camera import CameraModel

        if self.name == "neon":
            return CameraModel(np.array(NEON_CAMERA_MATRIX, dtype=np.float64),
                               np.array(NEON_DIST_COEFS, dtype=np.float64), 1600, 1200,
                               source="neon:typical")
        return CameraModel.invisible_default()


_FIT = ("diagnose.table_fit on parallax-walking/offset_vs_distance.csv ({dev}, both components, "
        "20 bins, medians of 12 wearers, relative offsets, weights 1/σ² from the quartiles), "
        "extended model chosen by held-out error (alternating distance ranges); " + CITATION)

DEVICES: dict[str, DeviceSpec] = {
    "invisible": DeviceSpec(
        "invisible",
        eye_mm=(46.4, 5.1, PRIOR_EYE_Z_MM),
        z0_mm=PRIOR_Z0_MM,
        near_mm=0.0,
        intrinsics="CameraModel.invisible_default (DESIGN §3); each unit's scene_camera.json "
                   "is better (principal points differ by 10–25 px)",
        provenance={
            "eye_mm": "x, y: " + _FIT.format(dev="invisible") + "; x 46.4 ± 0.9 mm, "
                      "y 5.1 ± 0.3 mm (1 SE): the eye sits right of (and slightly below) the "
                      "camera on the left temple. z: DESIGN §5 prior; the table cannot tell it "
                      "(95 % interval wider than its realistic range).",
            "z0_mm": "DESIGN §5 prior (2 m): relative offsets cannot tell it (it only shifts "
                     "the whole curve).",
            "near_mm": "none: the near_depth effect fitted on the same data (124 ± 13 mm) "
                       "raises the held-out error (by 0.08°), so it is not kept; the curve's "
                       "flattening below 25 cm is what an eye 25 mm behind the camera gives "
                       "(docs/real-data.md). `--effect near_depth=124` simulates the fit.",
        },
        hardware_version="1"),
    "neon": DeviceSpec(
        "neon",
        eye_mm=(-2.5, 13.5, PRIOR_EYE_Z_MM),
        z0_mm=PRIOR_Z0_MM,
        near_mm=166.9,
        intrinsics="a typical Neon calibration.bin (1600 × 1200); each module's own "
                   "calibration.bin (realtime API / Cloud export) is better",
        provenance={
            "eye_mm": "x, y: " + _FIT.format(dev="neon") + "; x −2.5 ± 0.1 mm, y 13.5 ± 0.5 mm "
                      "(1 SE): the camera sits above the eyes. z: DESIGN §5 prior (not "
                      "identifiable on this table).",
            "z0_mm": "DESIGN §5 prior (2 m): relative offsets cannot tell it.",
            "near_mm": "fit of the near_depth effect with the eye (same data): 166.9 ± 7.9 mm; "
                       "it lowers the held-out error by 0.42° (docs/real-data.md).",
        },
        hardware_version="2"),
}


def device_spec(name: str) -> DeviceSpec:
    """The registry entry of ``name`` (``"invisible"`` or ``"neon"``, any case).

    Raises
    ------
    ValueError
        An unknown name (the message lists the known ones).
    """
    key = str(name).strip().lower()
    if key not in DEVICES:
        raise ValueError(f"unknown device {name!r}; known: {', '.join(DEVICES)}")
    return DEVICES[key]


def device_from_label(label: object) -> str:
    """The registry name a free-text label names (``"Neon (simulated)"`` → ``"neon"``), or
    ``"invisible"`` when it names none: everything before the registry was Invisible."""
    said = str(label or "").lower()
    return next((name for name in DEVICES if name in said), "invisible")


def device_from_hardware_version(version: str) -> str | None:
    """The registry name for the realtime API's ``Hardware.version`` ("1" Invisible,
    "2" Neon), or None when it names no known device."""
    for spec in DEVICES.values():
        if str(version).strip() == spec.hardware_version:
            return spec.name
    return None


#: Cyclopean eye in the camera frame, mm: Pupil Invisible's measured entry.
NOMINAL_EYE_MM: tuple[float, float, float] = DEVICES["invisible"].eye_mm

#: The device's implicit depth, mm: its gaze mapping is right for targets at z = Z0.
NOMINAL_Z0_MM: float = DEVICES["invisible"].z0_mm

#: Pupil Invisible's nearest depth, mm (the ``near_depth`` effect's value for it).
NOMINAL_NEAR_MM: float = DEVICES["invisible"].near_mm

#: The eye-to-camera baseline the pose-uncertainty term of the correction uses, mm (the
#: horizontal offset of :data:`NOMINAL_EYE_MM`).
PARALLAX_BASELINE_MM: float = NOMINAL_EYE_MM[0]
