"""The offsets training uses: Eq. 1–2 for the training wearer, Eq. 6 for test wearers.

The formulas themselves are the Foundation's (pupil_gazecorr.core.offsets, tested there); these
tests check that training applies them as the paper does, on hand-computed cases.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pupil_gazecorr.core.camera import CameraModel
from pupil_gazecorr.core.dataset import Dataset
from pupil_gazecorr.core.geometry import direction_from_angles, from_angular, to_angular
from training.preprocess import apply_offset, prepare
from training.protocol import ContractPair


def _dataset(targets, gaze_dirs, normals):
    cam = CameraModel.invisible_default()
    px = cam.points_to_pixels(gaze_dirs * 1000.0)
    n = len(targets)
    df = pd.DataFrame({"wearer": "w", "session": "s", "timestamp_ns": np.arange(n),
                       "gaze_x_px": px[:, 0], "gaze_y_px": px[:, 1],
                       "target_x_mm": targets[:, 0], "target_y_mm": targets[:, 1],
                       "target_z_mm": targets[:, 2], "normal_x": normals[:, 0],
                       "normal_y": normals[:, 1], "normal_z": normals[:, 2],
                       "screen_u_mm": 0.0, "screen_v_mm": 0.0, "distance_mm": targets[:, 2]})
    return Dataset(None, df, {"camera": cam.to_dict()})


def test_offset_then_reprojection_puts_the_gaze_on_the_target_for_a_pure_offset():
    # Two targets straight ahead-ish on fronto-parallel screens; the gaze is off by exactly
    # (−0.6°, +0.3°) at both: Eq. 1–2 gives (0.6°, −0.3°) whatever the weights.
    t = np.array([[0.0, 0.0, 1000.0], [100.0, -50.0, 700.0]])
    ta = to_angular(t)
    off = np.radians([-0.6, 0.3])
    dirs = direction_from_angles(ta[:, 0] + off[0], ta[:, 1] + off[1])
    normals = np.tile([0.0, 0.0, -1.0], (2, 1))
    samples, rho, ok = prepare(_dataset(t, dirs, normals))
    assert ok.all()
    np.testing.assert_allclose(np.degrees(rho), [0.6, -0.3], atol=1e-6)
    # ġ' = ġ + ρ re-projected (Eq. 3) is then the target itself, d included
    np.testing.assert_allclose(samples.gaze[:, :2], ta[:, :2], atol=1e-9)
    np.testing.assert_allclose(samples.gaze[:, 2], ta[:, 2], rtol=1e-6)


def test_reprojection_moves_d_onto_the_plane_and_keeps_the_angles():
    plane_point, normal = np.array([0.0, 0.0, 800.0]), np.array([0.0, 0.0, -1.0])
    g = np.array([[0.1, -0.05, 812.0]])
    out = apply_offset(g, [0.02, 0.01], plane_point, normal)
    np.testing.assert_allclose(out[0, :2], [0.12, -0.04])
    # on the plane z = 800: d = 800 · ‖(tan θ, tan φ, 1)‖
    assert abs(from_angular(out)[0, 2] - 800.0) < 1e-9
    assert abs(out[0, 2] - 800.0 * np.sqrt(np.tan(0.12) ** 2 + np.tan(-0.04) ** 2 + 1)) < 1e-9


def test_eq6_weights_every_distance_equally_however_many_fixations_it_has():
    # CalNN stand-in that predicts the target itself; the wearer's gaze is off by 1° at
    # 50 cm (3 fixations) and by 3° at 1 m (1 fixation): Eq. 6 gives 2°, not 1.5°.
    t = np.array([[0, 0, 500.0], [50, 0, 500.0], [0, 50, 500.0], [0, 0, 1000.0]])
    ta = to_angular(t)
    delta = np.radians([1.0, 1.0, 1.0, 3.0])
    gaze = ta.copy()
    gaze[:, 0] -= delta
    pair = ContractPair(cornn=lambda x: x[:, 3:], calnn=lambda x: x[:, 3:])
    rho = pair.offset_arrays(np.tile([0, 0, -1.0], (4, 1)), ta, gaze, t[:, 2])
    np.testing.assert_allclose(np.degrees(rho), [2.0, 0.0], atol=1e-9)
