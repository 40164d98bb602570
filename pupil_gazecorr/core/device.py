"""The nominal device: the numbers every area assumes about the glasses until told otherwise.

The forward model (:mod:`pupil_gazecorr.sim.model`), the CorPara baseline and the
correction's uncertainty estimate all start from these; a measured or fitted geometry
replaces them where one is known. Camera frame (docs/architecture.md): x right, y down,
z forward, millimetres, origin at the scene camera's centre.
"""

from __future__ import annotations

#: Cyclopean eye in the camera frame, mm: the first Pupil Invisible estimate (DESIGN §5).
NOMINAL_EYE_MM: tuple[float, float, float] = (65.0, 5.0, -25.0)

#: The device's implicit depth, mm: its gaze mapping is right for targets at z = Z0.
NOMINAL_Z0_MM: float = 2000.0

#: The eye-to-camera baseline the pose-uncertainty term of the correction uses, mm (the
#: horizontal offset of :data:`NOMINAL_EYE_MM`).
PARALLAX_BASELINE_MM: float = NOMINAL_EYE_MM[0]
