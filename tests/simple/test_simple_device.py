"""The drop-in Device against the simulated Companion, in process (the real client inside).

One simulated device serves a bias-free wearer looking at a screen at 50 cm; the analytic
oracle CorNN makes the corrected gaze's expected value exact, so these tests check the
plumbing: types, records, raw data, offsets, profiles, intrinsics, disabled correction.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pytest
from pupil_labs.realtime_api import simple as upstream
from pupil_labs.realtime_api.simple import MatchedGazeEyesSceneItem, MatchedItem, SimpleVideoFrame
from pupil_labs.realtime_api.streaming.gaze import GazeData

from pupil_gazecorr.core.camera import CameraModel
from pupil_gazecorr.core.geometry import angular_error_deg, to_angular
from pupil_gazecorr.correction import CorrectionRecord
from pupil_gazecorr.simple import Device

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def sim():
    from pupil_gazecorr.companion import SimulatedDevice, SimWorld
    from pupil_gazecorr.sim.model import Wearer

    world = SimWorld(wearer=Wearer("bias-free", noise_deg=0.05), blink_rate_hz=0.0)
    world.set_screen_pose([0.0, math.radians(10), 0.0], [0.0, 0.0, 500.0])
    world.set_target_uv(60.0, -40.0)
    with SimulatedDevice(world=world) as s:
        yield s


CAMERA = CameraModel.invisible_default()


def gaze_error_deg(gaze, sim, camera=CAMERA):
    target = np.array(sim.world.truth()["target_mm"])
    return angular_error_deg(to_angular(camera.pixels_to_rays(np.array([[gaze.x, gaze.y]]))),
                             to_angular(target))[0]


def wait_for(device, status="corrected", timeout=10.0):
    t_end = time.time() + timeout
    while time.time() < t_end:
        g = device.receive_gaze_datum(timeout_seconds=1.0)
        if g is not None and device.last_correction.status == status:
            return g
    raise AssertionError(f"no gaze with status {status!r} in {timeout} s "
                         f"(last: {device.last_correction})")


def test_gaze_only_script_is_corrected_with_the_same_types(sim, oracle_path, config_dir):
    dev = Device(sim.address, sim.port, cornn=oracle_path)
    try:
        g = wait_for(dev)
        assert type(g) is GazeData
        rec = dev.last_correction
        assert isinstance(rec, CorrectionRecord) and dev.correction_for(g) is rec
        assert (g.x, g.y) == (rec.x, rec.y) and g.worn
        raw = dev.raw_gaze_for(g)
        assert type(raw) is GazeData and (raw.x, raw.y) == (rec.raw_x, rec.raw_y)
        assert raw.timestamp_unix_seconds == g.timestamp_unix_seconds
        assert gaze_error_deg(g, sim) < 0.5 < gaze_error_deg(raw, sim)
        assert dev.pose_tracker.frames_with_screen > 0   # the world stream was started for us
        assert not math.isnan(rec.screen_u_mm)
        assert dev.phone_name and dev.version_glasses == "1"   # the original API still works

        item = dev.receive_matched_scene_video_frame_and_gaze(timeout_seconds=5.0)
        assert type(item) is MatchedItem and type(item.frame) is SimpleVideoFrame
        assert type(item.gaze) is GazeData
        rec = dev.correction_for(item.gaze)
        assert rec.status == "corrected" and gaze_error_deg(item.gaze, sim) < 0.5
        # the same frame is returned untouched
        assert item.frame.bgr_pixels.shape == (1080, 1088, 3)
    finally:
        dev.close()


def test_not_worn_is_passed_through_with_its_status(sim, oracle_path, config_dir):
    dev = Device(sim.address, sim.port, cornn=oracle_path)
    try:
        wait_for(dev)
        sim.world.set_worn(False)
        g = wait_for(dev, "not_worn")
        assert not g.worn and (g.x, g.y) == (dev.last_correction.raw_x, dev.last_correction.raw_y)
    finally:
        sim.world.set_worn(True)
        dev.close()


def test_a_declared_companion_offset_is_removed_before_correcting(sim, oracle_path, config_dir):
    # The simulated app applies no offset; declaring one shifts the input by it, which the
    # raw datum keeps and the correction record shows.
    dev = Device(sim.address, sim.port, cornn=oracle_path, companion_offset_px=(10.0, -5.0))
    try:
        g = wait_for(dev)
        rec = dev.correction_for(g)
        raw = dev.raw_gaze_for(g)
        assert raw.x == pytest.approx(rec.raw_x + 10.0) and raw.y == pytest.approx(rec.raw_y - 5.0)
    finally:
        dev.close()


def test_profile_from_the_environment(sim, oracle_path, config_dir, monkeypatch):
    from pupil_gazecorr.correction.profiles import Profile, save_profile

    save_profile(Profile("tester", rho_rad=(math.radians(2.0), 0.0)))
    monkeypatch.setenv("GAZECORR_PROFILE", "tester")
    dev = Device(sim.address, sim.port, cornn=oracle_path)
    try:
        assert dev.corrector.rho_rad == pytest.approx((math.radians(2.0), 0.0))
        g = wait_for(dev)
        assert gaze_error_deg(g, sim) > 1.0    # a wrong ρ shows: the profile is in use
    finally:
        dev.close()


def test_missing_model_disables_correction_loudly_but_the_device_works(sim, tmp_path, config_dir):
    with pytest.warns(RuntimeWarning, match="gaze correction disabled"):
        dev = Device(sim.address, sim.port, cornn=tmp_path / "absent.onnx")
    try:
        assert "cannot read model file" in dev.correction_disabled_reason
        g = dev.receive_gaze_datum(timeout_seconds=5.0)
        assert type(g) is GazeData and dev.last_correction.status == "disabled"
        assert (g.x, g.y) == (dev.last_correction.raw_x, dev.last_correction.raw_y)
    finally:
        dev.close()


def test_neon_intrinsics_come_from_get_calibration(oracle_path, config_dir):
    from pupil_gazecorr.companion import SimulatedDevice

    with SimulatedDevice(neon=True) as neon:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            dev = Device(neon.address, neon.port, cornn=oracle_path, track_screen=False)
        try:
            cam = dev.corrector.camera
            assert cam.source.startswith("neon:") and (cam.width, cam.height) == (1600, 1200)
            np.testing.assert_allclose(cam.camera_matrix, neon.world.device.camera.camera_matrix,
                                       rtol=1e-6)
        finally:
            dev.close()


def test_a_given_scene_camera_json_wins(sim, oracle_path, config_dir, invisible_export):
    dev = Device(sim.address, sim.port, cornn=oracle_path, track_screen=False,
                 scene_camera=invisible_export / "scene_camera.json")
    try:
        assert dev.corrector.camera.serial == "rx7vp"
        assert dev.pose_tracker is None
        g = dev.receive_gaze_datum(timeout_seconds=5.0)
        assert dev.last_correction.status == "no_screen" and (g.x, g.y) == (
            dev.last_correction.raw_x, dev.last_correction.raw_y)
    finally:
        dev.close()


def test_the_background_tracker_follows_a_moving_screen(sim, oracle_path, config_dir):
    dev = Device(sim.address, sim.port, cornn=oracle_path)
    try:
        wait_for(dev)
        sim.world.set_screen_pose([math.radians(-15), math.radians(25), 0.0], [80.0, -40.0, 800.0])
        t_moved = time.time()
        time.sleep(0.6)
        errs, dists = [], []
        # until 11 corrected samples of the moved screen: under load (a test beside this one)
        # the pose process may take a while to follow, which is not what this test is about
        t_end = time.time() + 10.0
        while time.time() < t_end and len(errs) <= 10:
            g = dev.receive_gaze_datum(timeout_seconds=1.0)
            if g is None or g.timestamp_unix_seconds < t_moved + 0.5:
                continue
            rec = dev.correction_for(g)
            if rec.status == "corrected":
                errs.append(gaze_error_deg(g, sim))
                dists.append(rec.distance_mm)
        target = np.array(sim.world.truth()["target_mm"])
        assert len(errs) > 10
        assert np.mean(errs) < 0.3
        assert np.median(dists) == pytest.approx(np.linalg.norm(target), rel=0.01)
    finally:
        sim.world.set_screen_pose([0.0, math.radians(10), 0.0], [0.0, 0.0, 500.0])
        dev.close()


def test_discover_one_device_returns_the_corrected_device(oracle_path, config_dir):
    from pupil_gazecorr.companion import SimulatedDevice
    from pupil_gazecorr.simple import discover_devices, discover_one_device

    with SimulatedDevice(discovery=True) as s:
        dev = discover_one_device(10.0, cornn=oracle_path)
        # the first device that answers: ours, unless a test beside this one (a parallel
        # run) announces its own simulated device on this host too
        assert isinstance(dev, Device)
        try:
            assert dev.corrector is not None
            if dev.port == s.port:
                assert dev.phone_name == s.name
        finally:
            dev.close()
        # A generous window: zeroconf answers late on a loaded 2-core machine.
        found = discover_devices(5.0, cornn=oracle_path, track_screen=False)
        try:
            assert any(isinstance(d, Device) and d.port == s.port for d in found)
        finally:
            for d in found:
                d.close()


def test_receive_corrected_gaze_returns_the_datum_and_its_record_together(sim, oracle_path,
                                                                         config_dir):
    dev = Device(sim.address, sim.port, cornn=oracle_path)
    try:
        wait_for(dev)
        got = dev.receive_corrected_gaze(timeout_seconds=2.0)
        assert type(got.gaze) is GazeData and isinstance(got.correction, CorrectionRecord)
        assert (got.gaze.x, got.gaze.y) == (got.correction.x, got.correction.y)
        assert dev.correction_for(got.gaze) is got.correction is dev.last_correction
        # the record belongs to that very datum: an equal copy is not it
        assert dev.correction_for(GazeData(*got.gaze)) is None
    finally:
        dev.close()


def test_set_profile_corrects_with_another_wearer_from_the_next_sample(sim, oracle_path,
                                                                      config_dir):
    from pupil_gazecorr.correction import Profile

    dev = Device(sim.address, sim.port, cornn=oracle_path)
    try:
        good = wait_for(dev)
        assert gaze_error_deg(good, sim) < 0.5 and dev.profile is None
        tracker = dev.pose_tracker
        dev.set_profile(Profile("shifted", rho_rad=(math.radians(2.0), 0.0)))
        assert dev.profile.name == "shifted" and dev.pose_tracker is tracker
        assert dev.corrector.rho_rad == pytest.approx((math.radians(2.0), 0.0))
        g = wait_for(dev)
        assert gaze_error_deg(g, sim) > 1.0   # the new ρ is in use
    finally:
        dev.close()


def test_a_profile_set_while_gaze_waits_applies_to_the_waiting_gaze_too(sim, oracle_path,
                                                                       config_dir):
    """Gaze is corrected as it arrives; whatever arrived before ``set_profile`` and was not
    yet handed out (a script that records every datum, and paused) comes out under the new
    profile, as "from the next sample" says."""
    from pupil_gazecorr.correction import Profile

    dev = Device(sim.address, sim.port, cornn=oracle_path, gaze_slack_s=float("inf"))
    try:
        wait_for(dev)
        time.sleep(0.3)                       # ~60 data wait, corrected with ρ = 0
        assert len(dev.gaze_delivery._items) > 10
        dev.set_profile(Profile("shifted", rho_rad=(math.radians(2.0), 0.0)))
        g = wait_for(dev)
        assert gaze_error_deg(g, sim) > 1.0
    finally:
        dev.close()


def test_a_stopped_world_stream_stays_stopped(sim, oracle_path, config_dir):
    """The frame pump pulls world frames through the client's public API only while the
    script is receiving: after ``streaming_stop()`` nothing restarts the stream behind its back."""
    dev = Device(sim.address, sim.port, cornn=oracle_path)
    try:
        wait_for(dev)
        assert dev.receive_scene_video_frame(timeout_seconds=2.0) is not None  # served as before
        dev.streaming_stop()
        time.sleep(0.5)
        frames = dev.pose_tracker.n_frames
        time.sleep(0.6)
        assert dev.pose_tracker.n_frames == frames and not dev.is_currently_streaming
        assert wait_for(dev) is not None     # the next gaze call starts everything again
    finally:
        dev.close()


def _world_sessions(sim) -> int:
    return int(sim.stats.get("world_sessions", 0))


def test_a_script_reading_only_matched_items_decodes_each_frame_once(sim, oracle_path,
                                                                      config_dir):
    """Its own frames give the pose, estimated as they come: the drop-in opens no scene
    stream (nor a pose process) of its own until the script reads streamed gaze."""
    before = _world_sessions(sim)
    dev = Device(sim.address, sim.port, cornn=oracle_path)
    try:
        for _ in range(5):
            item = dev.receive_matched_scene_video_frame_and_gaze(timeout_seconds=5.0)
            assert item is not None
        rec = dev.correction_for(item.gaze)
        assert rec is not None and rec.status == "corrected"
        assert gaze_error_deg(item.gaze, sim) < 0.5
        time.sleep(0.5)
        assert _world_sessions(sim) - before == 1          # the original's stream only
        wait_for(dev)                  # streamed gaze: the drop-in reads the scene itself too
        deadline = time.monotonic() + 10.0
        while _world_sessions(sim) - before < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _world_sessions(sim) - before == 2
    finally:
        dev.close()


def test_the_matched_scene_eyes_and_gaze_call_returns_the_gaze_corrected(sim, oracle_path,
                                                                        config_dir, monkeypatch):
    """The simulated Invisible has no eye cameras, so the upstream call that matches scene,
    eyes and gaze is given the one thing it lacks: it matches the real scene frame and gaze
    from the simulated Companion (the upstream scene-and-gaze match) with a blank eyes
    frame. Everything after that is the drop-in's own path: the gaze must come back
    corrected against the pose in that scene frame, the frames untouched."""
    upstream_items = []

    def with_blank_eyes(self, timeout_seconds=None):
        item = upstream.Device.receive_matched_scene_video_frame_and_gaze(self, timeout_seconds)
        if item is None:
            return None
        eyes = SimpleVideoFrame(np.zeros((192, 384, 3), np.uint8), item.gaze.timestamp_unix_seconds)
        upstream_items.append(MatchedGazeEyesSceneItem(item.frame, eyes, item.gaze))
        return upstream_items[-1]

    monkeypatch.setattr(upstream.Device, "receive_matched_scene_and_eyes_video_frames_and_gaze",
                        with_blank_eyes)
    dev = Device(sim.address, sim.port, cornn=oracle_path)
    try:
        wait_for(dev)
        item = dev.receive_matched_scene_and_eyes_video_frames_and_gaze(timeout_seconds=5.0)
        sent = upstream_items[-1]
        assert type(item) is MatchedGazeEyesSceneItem and type(item.gaze) is GazeData
        assert item.scene is sent.scene and item.eyes is sent.eyes
        rec = dev.correction_for(item.gaze)
        assert rec is not None and rec.status == "corrected" and dev.last_correction is rec
        assert (item.gaze.x, item.gaze.y) == (rec.x, rec.y)
        assert (rec.raw_x, rec.raw_y) == (sent.gaze.x, sent.gaze.y)
        assert math.hypot(item.gaze.x - sent.gaze.x, item.gaze.y - sent.gaze.y) > 5.0   # pixels
        assert item.gaze.timestamp_unix_seconds == sent.gaze.timestamp_unix_seconds
        assert gaze_error_deg(item.gaze, sim) < 0.5 < gaze_error_deg(sent.gaze, sim)
        assert not math.isnan(rec.screen_u_mm)
    finally:
        dev.close()
