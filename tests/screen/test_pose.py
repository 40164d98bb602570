"""Screen pose from rendered frames at known poses: accuracy, partial views, refusals.

Every frame here is rendered by ``pupil_gazecorr.sim.render`` (simulated data, the true
Invisible lens) and goes through real OpenCV ArUco detection; errors are printed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pupil_gazecorr.screen import (
    Detections,
    MarkerLayout,
    detect_markers,
    estimate_pose,
    points_from_screen_uv,
    screen_uv_from_points,
)
from pupil_gazecorr.sim.render import pose_looking_at, render_scene

DISTANCES = (450, 700, 1000, 1500)
TILTS = ((0, 0), (30, 0), (0, 45), (-45, 0), (25, -25))
ROLLS = (0, 15, -30)


def _report(capsys, title, rows):
    """Print a per-distance table of pose errors to the test output, even when passing."""
    rows = np.array(rows, float)
    with capsys.disabled():
        print(f"\n{title}")
        print("  distance  frames  pos_err_mm max (% of dist)  normal_err_deg mean / max  "
              "normal_sd_deg mean  reproj_px mean")
        for d in np.unique(rows[:, 0]):
            r = rows[rows[:, 0] == d]
            print(f"  {d:7.0f}  {len(r):6d}  {r[:, 1].max():8.2f} ({100 * (r[:, 1] / d).max():.3f} %)"
                  f"       {r[:, 2].mean():.3f} / {r[:, 2].max():.3f}"
                  f"            {r[:, 3].mean():.3f}          {r[:, 4].mean():.3f}")


def test_four_markers_give_the_pose_within_half_a_percent_and_half_a_degree(
        camera, layout, frame_at, capsys, pose_errors):
    # 60 frames: 0.45–1.5 m, tilts up to 45° about either axis, in-plane rolls up to 30°,
    # screen centre off the optical axis. Measured: ≤ 0.2 % of distance and ≤ 0.25°
    # (docs/screen.md); the bound leaves 2× margin. A 0.5° normal error moves the plane by
    # 2 mm at the screen's edge (265 mm · tan 0.5°): below the 1 % depth error the
    # correction pipeline tolerates.
    rows = []
    for d in DISTANCES:
        for i, tilt in enumerate(TILTS):
            for roll in ROLLS:
                offset = (0.12 * ((i % 3) - 1), 0.06 * ((roll > 0) - (roll < 0)))
                rvec, tvec = pose_looking_at(d, tilt, roll, center_mm=(d * offset[0], d * offset[1], d))
                if not _markers_in_frame(camera, layout, rvec, tvec)[0].all():
                    offset = (0.0, 0.0)  # near and tilted, the screen fills the frame: centre it
                img, rvec, tvec = frame_at(d, tilt, roll, offset, target_uv_mm=(40, -30))
                assert _markers_in_frame(camera, layout, rvec, tvec)[0].all()
                pose = estimate_pose(img, camera, layout, timestamp_ns=1)
                assert pose is not None and pose.ok, (d, tilt, roll, pose and pose.quality)
                assert pose.marker_ids == (0, 1, 2, 3), (d, tilt, roll, offset, pose.marker_ids)
                pos_err, ang_err = pose_errors(pose, rvec, tvec)
                rows.append((d, pos_err, ang_err, pose.quality.normal_sd_deg, pose.reprojection_px))
                assert pos_err < 0.005 * d, (d, tilt, roll, pos_err)
                assert ang_err < 0.5, (d, tilt, roll, ang_err)
    _report(capsys, "4 markers, clean frames (simulated, 60 poses)", rows)


def _markers_in_frame(camera, layout, rvec, tvec):
    from pupil_gazecorr.core.geometry import rotation_from_rvec

    pts = layout.marker_corners_mm() @ rotation_from_rvec(rvec).T + tvec
    inside = camera.in_image(camera.points_to_pixels(pts), margin=-8)
    outside = ~camera.in_image(camera.points_to_pixels(pts), margin=8)
    return inside.all(axis=1), outside.all(axis=1)


@pytest.mark.parametrize("distance", [450, 700, 1000])
@pytest.mark.parametrize("n_visible", [2, 3])
def test_two_or_three_markers_off_frame_still_give_a_trusted_pose(
        camera, layout, distance, n_visible, pose_errors):
    # Slide the screen sideways until the rest leave the frame: upright, two markers go
    # together; rolled by 35°, one corner leaves first.
    roll = 5 if n_visible == 2 else 35
    for shift in np.linspace(0.0, 1.5, 301):
        centre = (distance * shift, 0.0, distance)
        rvec, tvec = pose_looking_at(distance, (10, -15), roll, center_mm=centre)
        inside, outside = _markers_in_frame(camera, layout, rvec, tvec)
        if inside.sum() == n_visible and (inside | outside).all():
            break
    else:
        pytest.fail("no pose with exactly that many markers in the frame")
    pose = estimate_pose(render_scene(camera, layout, rvec, tvec), camera, layout)
    assert pose is not None and pose.ok and pose.n_markers == n_visible, pose and pose.quality
    assert set(pose.marker_ids) == {layout.ids[k] for k in np.flatnonzero(inside)}
    pos_err, ang_err = pose_errors(pose, rvec, tvec)
    print(f"{n_visible} markers in frame at {distance} mm: {pos_err:.2f} mm, {ang_err:.3f}°")
    assert pos_err < 0.01 * distance and ang_err < 1.0


@pytest.mark.parametrize("hidden", [(0,), (2,), (1, 3), (0, 1), (1, 2)])
@pytest.mark.parametrize(("distance", "tilt"), [(500, (0, 0)), (1000, (35, 0)), (1500, (0, -40))])
def test_covered_markers_two_or_three_left_give_a_pose_within_one_percent_and_one_degree(
        camera, layout, frame_at, hidden, distance, tilt, pose_errors):
    img, rvec, tvec = frame_at(distance, tilt, 10, hidden_markers=hidden)
    pose = estimate_pose(img, camera, layout)
    assert pose is not None and pose.ok and pose.n_markers == 4 - len(hidden), pose and pose.quality
    pos_err, ang_err = pose_errors(pose, rvec, tvec)
    print(f"hidden {hidden} at {distance} mm tilt {tilt}: {pos_err:.2f} mm, {ang_err:.3f}°, "
          f"stated σ {pose.quality.normal_sd_deg:.3f}°")
    assert pos_err < 0.01 * distance and ang_err < 1.0
    # The stated uncertainty covers the error (3 σ).
    assert ang_err < 3 * pose.quality.normal_sd_deg


def test_one_marker_is_refused_with_nan_geometry(camera, layout, frame_at):
    img, _, _ = frame_at(700, hidden_markers=(0, 1, 2))
    pose = estimate_pose(img, camera, layout, timestamp_ns=42)
    assert pose is not None and not pose.ok and pose.status == "too_few_markers"
    assert pose.n_markers == 1 and pose.marker_ids == (3,) and pose.timestamp_ns == 42
    assert np.isnan(pose.tvec).all() and np.isnan(pose.plane.normal).all()


def test_no_markers_gives_none(camera, layout):
    background_only = render_scene(camera, layout, np.zeros(3), np.array([0.0, 0.0, -900.0]))
    assert estimate_pose(background_only, camera, layout) is None
    assert estimate_pose(np.zeros((1080, 1088), np.uint8), camera, layout) is None


def test_two_markers_far_away_are_refused_as_too_uncertain(camera, layout, frame_at):
    # At 3 m two markers span ~15 px each: the normal is known to ±5°; refuse it rather
    # than hand a tilt that is a guess to the correction. All four are still trusted.
    img, rvec, tvec = frame_at(3000, hidden_markers=(1, 3))
    pose = estimate_pose(img, camera, layout)
    assert pose.status in ("uncertain", "ambiguous") and not pose.ok
    full, _, _ = frame_at(3000)
    assert estimate_pose(full, camera, layout).ok


@pytest.mark.parametrize(("noise", "blur"), [(5.0, 0.0), (0.0, 1.0), (8.0, 1.5)])
@pytest.mark.parametrize(("distance", "tilt", "roll"), [(450, (30, 0), 0), (1000, (0, 40), 20),
                                                        (1500, (15, 15), -10)])
def test_noise_and_blur_keep_the_pose_within_one_percent_and_one_degree(
        camera, layout, frame_at, noise, blur, distance, tilt, roll, pose_errors, degrade):
    img, rvec, tvec = frame_at(distance, tilt, roll, (0.1, 0.05), target_uv_mm=(0, 0))
    img = degrade(img, noise, blur, seed=distance)
    pose = estimate_pose(img, camera, layout)
    # Heavy noise on blurred far markers (5 px cells) can cost the smallest marker; the
    # pose must stay trusted and accurate with the rest.
    assert pose is not None and pose.ok and pose.n_markers >= (4 if noise * blur == 0 else 3), \
        pose and pose.quality
    pos_err, ang_err = pose_errors(pose, rvec, tvec)
    print(f"noise {noise} blur {blur} at {distance} mm: {pose.n_markers} markers, "
          f"{pos_err:.2f} mm, {ang_err:.3f}°")
    assert pos_err < 0.01 * distance and ang_err < 1.0


def test_edge_refinement_beats_cornersubpix_on_the_same_frames(camera, layout, frame_at, capsys, degrade):
    from pupil_gazecorr.core.geometry import rotation_from_rvec

    err = {"edges": [], "subpix": []}
    for d, tilt, blur in [(450, (30, 0), 0.0), (800, (0, 40), 1.0), (1200, (20, 20), 0.0),
                          (1500, (0, 0), 1.0)]:
        img, rvec, tvec = frame_at(d, tilt, 10, (0.1, -0.1))
        img = degrade(img, 3.0, blur, seed=d)
        for method in err:
            det = detect_markers(img, layout, camera, refine=method)
            truth = camera.points_to_pixels(
                layout.object_points(det.ids) @ rotation_from_rvec(rvec).T + tvec).reshape(-1, 4, 2)
            err[method].append(np.linalg.norm(det.corners - truth, axis=-1).ravel())
    rms = {m: float(np.sqrt(np.mean(np.concatenate(e) ** 2))) for m, e in err.items()}
    with capsys.disabled():
        print(f"\ncorner RMS error on 4 frames (simulated): edges {rms['edges']:.3f} px, "
              f"cornerSubPix {rms['subpix']:.3f} px")
    assert rms["edges"] < 0.5 * rms["subpix"] and rms["edges"] < 0.3


def test_wrong_dictionary_or_ids_find_nothing(camera, frame_at):
    img, _, _ = frame_at(700)
    other_dict = MarkerLayout(dictionary="DICT_5X5_50")
    assert estimate_pose(img, camera, other_dict) is None
    other_ids = MarkerLayout(ids=(10, 11, 12, 13))
    det = detect_markers(img, other_ids)
    assert det.n_markers == 0 and det.other_ids == (0, 1, 2, 3)
    assert estimate_pose(det, camera, other_ids) is None


def test_a_marker_seen_twice_is_dropped_and_the_rest_still_fit(camera, layout, frame_at, pose_errors):
    img, rvec, tvec = frame_at(600, (0, 20), 0)
    img = img.copy()
    # Paste a second copy of marker 0 onto the background, below the screen.
    patch = np.full((120, 120), 255, np.uint8)
    patch[15:105, 15:105] = layout.marker_image(0, 90)
    img[900:1020, 480:600] = patch[..., None]
    det = detect_markers(img, layout, camera)
    assert det.duplicate_ids == (0,) and tuple(det.ids) == (1, 2, 3)
    pose = estimate_pose(det, camera, layout)
    assert pose.ok and pose.n_markers == 3
    assert pose_errors(pose, rvec, tvec)[1] < 1.0


def test_a_misplaced_marker_is_excluded_as_an_outlier(camera, layout, frame_at, pose_errors):
    img, rvec, tvec = frame_at(800, (20, 0), 0)
    det = detect_markers(img, layout, camera)
    corners = det.corners.copy()
    corners[3] += (14.0, -9.0)  # marker 3 stuck ~15 mm away from where the layout says
    bad = det._replace(corners=corners)
    pose = estimate_pose(bad, camera, layout)
    assert pose.ok and pose.quality.excluded_ids == (3,) and pose.marker_ids == (0, 1, 2)
    assert pose_errors(pose, rvec, tvec)[1] < 1.0
    strict = estimate_pose(bad, camera, layout, min_markers=4)
    assert strict.status == "reprojection" and not strict.ok


def test_screen_uv_helpers_invert_each_other_and_locate_the_target(camera, layout, frame_at):
    img, rvec, tvec = frame_at(700, (25, 10), 15)
    pose = estimate_pose(img, camera, layout)
    uv = np.array([[0.0, 0.0], [120.0, -80.0], [-250.0, 140.0]])
    pts = points_from_screen_uv(uv, pose)
    np.testing.assert_allclose(screen_uv_from_points(pts, pose), uv, atol=1e-9)
    from pupil_gazecorr.core.geometry import rotation_from_rvec

    truth = np.c_[uv, np.zeros(3)] @ rotation_from_rvec(rvec).T + tvec
    assert np.max(np.linalg.norm(pts - truth, axis=1)) < 2.0  # mm, at 0.7 m
    assert pose.plane.normal @ pose.plane.point < 0  # the normal faces the camera


def test_quality_reports_fit_and_uncertainty(camera, layout, frame_at):
    img, _, _ = frame_at(1000, (20, 0))
    q = estimate_pose(img, camera, layout).quality
    assert q.status == "ok" and q.n_corners == 16
    assert 0 < q.reprojection_px < 0.5 and q.max_error_px >= q.reprojection_px
    assert 0 < q.normal_sd_deg < 0.5 and 0 < q.position_sd_mm < 5
    assert q.covariance.shape == (6, 6) and np.all(np.linalg.eigvalsh(q.covariance) > 0)
    assert q.ambiguity > 3 or math.isinf(q.ambiguity)


def test_bad_images_raise_a_clear_error(layout):
    with pytest.raises(ValueError, match="uint8"):
        detect_markers(np.zeros((100, 100), np.float32), layout)
    with pytest.raises(ValueError, match="image"):
        detect_markers(np.zeros((4, 100, 100), np.uint8), layout)
    with pytest.raises(ValueError, match="refine"):
        detect_markers(np.zeros((100, 100), np.uint8), layout, refine="magic")


def test_detections_type_is_what_estimate_pose_accepts(camera, layout, frame_at):
    img, _, _ = frame_at(900)
    det = detect_markers(img, layout, camera)
    assert isinstance(det, Detections) and det.corners.shape == (4, 4, 2)
    assert det.image_size == (1088, 1080)
    np.testing.assert_allclose(estimate_pose(det, camera, layout).tvec,
                               estimate_pose(img, camera, layout).tvec)


def test_frames_through_h264_as_the_companion_streams_them_keep_the_pose(camera, layout, pose_errors):
    import io

    import av

    poses = [pose_looking_at(d, t, r) for d, t, r in [(500, (30, 0), 10), (1000, (0, 40), -15),
                                                      (1500, (20, 20), 5)]]
    frames = [render_scene(camera, layout, rv, tv, target_uv_mm=(0, 0)) for rv, tv in poses]
    buf = io.BytesIO()
    with av.open(buf, "w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=30)
        stream.width, stream.height, stream.pix_fmt = camera.width, camera.height, "yuv420p"
        stream.options = {"crf": "28", "preset": "ultrafast"}
        for f in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(f, format="bgr24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    buf.seek(0)
    with av.open(buf) as container:
        decoded = [fr.to_ndarray(format="bgr24") for fr in container.decode(video=0)]
    assert len(decoded) == 3
    for (rvec, tvec), img in zip(poses, decoded):
        pose = estimate_pose(img, camera, layout)
        assert pose.ok and pose.n_markers == 4
        pos_err, ang_err = pose_errors(pose, rvec, tvec)
        assert pos_err < 0.005 * tvec[2] and ang_err < 0.5


def test_an_image_of_another_size_than_the_camera_model_is_refused(camera, layout, frame_at):
    img, _, _ = frame_at(700)
    import cv2

    smaller = cv2.resize(img, (800, 794))
    pose = estimate_pose(smaller, camera, layout)
    assert pose.status == "camera_mismatch" and not pose.ok


def _assert_round_trip(camera, layout, pose_errors, cases):
    """Render with ``camera`` at each (distance, tilt, roll) and recover the pose with it."""
    for d, tilt, roll in cases:
        rvec, tvec = pose_looking_at(d, tilt, roll)
        img = render_scene(camera, layout, rvec, tvec)
        assert img.shape == (camera.height, camera.width, 3)
        pose = estimate_pose(img, camera, layout)
        assert pose is not None and pose.ok and pose.n_markers == 4, pose and pose.quality
        pos_err, ang_err = pose_errors(pose, rvec, tvec)
        assert pos_err < 0.005 * d and ang_err < 0.5, (d, tilt, roll, pos_err, ang_err)


def test_a_real_units_intrinsics_from_its_scene_camera_json_work_end_to_end(
        invisible_export, layout, pose_errors):
    from pupil_gazecorr.core.camera import CameraModel

    camera = CameraModel.from_scene_camera_json(invisible_export / "scene_camera.json")
    _assert_round_trip(camera, layout, pose_errors, [(500, (30, 0), 10), (1200, (0, 35), -20)])


def test_a_neon_scene_camera_1600x1200_works_end_to_end(neon_calibration, layout, pose_errors):
    from pupil_gazecorr.core.camera import CameraModel

    camera = CameraModel.from_neon_calibration(neon_calibration)
    assert (camera.width, camera.height) == (1600, 1200)
    _assert_round_trip(camera, layout, pose_errors, [(600, (20, 10), 5), (1400, (0, -30), 15)])


@pytest.mark.parametrize("distance", [1000, 2000])
def test_a_lone_marker_whose_pose_can_flip_is_refused_as_ambiguous(camera, layout, frame_at, distance):
    # Even when one marker is allowed, a small square seen nearly face-on has two IPPE
    # poses (tilted toward or away) that fit equally well: refuse rather than pick one.
    img, _, _ = frame_at(distance, hidden_markers=(1, 2, 3))
    pose = estimate_pose(img, camera, layout, min_markers=1)
    assert pose.status == "ambiguous" and pose.quality.ambiguity < 3 and np.isnan(pose.tvec).all()


def test_is_pose_answers_as_the_protocol_does_for_every_kind_of_object():
    import numpy as np

    from pupil_gazecorr.core.geometry import Plane
    from pupil_gazecorr.screen import KnownPose, PoseLike
    from pupil_gazecorr.screen.pose import is_pose

    things = [KnownPose(np.zeros(3), np.ones(3)), KnownPose(np.zeros(3), np.ones(3)),
              Plane(np.zeros(3), np.ones(3)), object(), None, (1, 2), "pose"]
    for _ in range(2):   # the second round answers from the per-type memo
        assert [is_pose(t) for t in things] == [isinstance(t, PoseLike) for t in things]
