"""The simulated world and the bytes on the wire, without a client."""

from __future__ import annotations

import base64
import struct
import time

import av
import numpy as np
import pytest
from pupil_labs.realtime_api.streaming.nal_unit import extract_payload_from_nal_unit

from pupil_gazecorr.companion import SimControl, SimulatedDevice, SimWorld, read_frame_stamp
from pupil_gazecorr.companion.h264 import H264Encoder, parameter_sets
from pupil_gazecorr.companion.neon import neon_calibration_bytes
from pupil_gazecorr.companion.rtp import (
    RtpClock,
    gaze_payload,
    h264_payloads,
    rtp_header,
    sender_report,
    split_annexb,
)
from pupil_gazecorr.companion.world import write_frame_stamp
from pupil_gazecorr.core.camera import CameraModel
from pupil_gazecorr.sim.model import Wearer, simulate_gaze_pixels


def test_gaze_is_the_forward_model_of_the_target_on_the_posed_screen():
    world = SimWorld(wearer=Wearer(bias_deg=(1.0, -0.5), noise_deg=0.0), blink_rate_hz=0.0)
    world.set_screen_pose((0.0, 0.3, 0.0), (50.0, -20.0, 700.0))
    world.set_target_uv(100.0, 40.0)
    target = np.asarray(world.truth()["target_mm"])
    t = time.time() + np.array([0.0, 0.5, 1.0])  # samples after the target was set
    x, y, worn = world.gaze_samples(t)
    expected = simulate_gaze_pixels(np.tile(target, (3, 1)), t - world._t0, world.device,
                                    world.wearer, rng=None)
    assert np.allclose(np.stack([x, y], 1), expected)
    assert worn.all()
    # the target is on the screen plane, at (u, v) in the screen frame
    n = np.asarray(world.truth()["screen_normal"])
    assert abs(n @ (target - np.array([50.0, -20.0, 700.0]))) < 1e-9


def test_each_sample_sees_the_target_of_its_own_timestamp():
    # The streamer stamps batches at their nominal 200 Hz times, slightly in the past: a
    # sample stamped before a target change must still show the old target.
    world = SimWorld(wearer=Wearer(noise_deg=0.0), blink_rate_hz=0.0)
    world.set_target_uv(-150.0, 0.0)
    before = time.time()
    time.sleep(0.01)
    world.set_target_uv(150.0, 0.0)
    after = time.time()
    x, _, _ = world.gaze_samples([before, after])
    x_old, _, _ = world.gaze_samples([before])
    assert x[0] == pytest.approx(x_old[0])
    assert x[1] - x[0] > 100.0  # 300 mm to the right at the default screen distance


def test_effects_change_the_reported_gaze():
    world = SimWorld(wearer=Wearer(noise_deg=0.0), blink_rate_hz=0.0)
    x0, y0, _ = world.gaze_samples([world._t0])
    world.set_effects({"implicit_depth": [800.0]})
    x1, y1, _ = world.gaze_samples([world._t0])
    assert abs(x1[0] - x0[0]) > 5.0
    assert world.truth()["effects"] == {"implicit_depth": [800.0]}
    world.set_effects({})
    assert world.gaze_samples([world._t0])[0][0] == pytest.approx(x0[0])


def test_blinks_clear_worn_for_their_share_of_time():
    world = SimWorld(blink_rate_hz=1.0, blink_duration_s=0.15, seed=3)
    t = world._t0 + np.arange(0, 60.0, 0.005)
    worn = np.concatenate([world.gaze_samples(t[i:i + 10])[2] for i in range(0, t.size, 10)])
    share = 1.0 - worn.mean()
    assert 0.08 < share < 0.22  # ≈ rate · duration = 0.15
    world.set_worn(False)
    assert not world.gaze_samples([t[-1] + 1.0])[2].any()


def test_frame_stamp_survives_h264():
    enc = H264Encoder(1088, 1080)
    dec = av.CodecContext.create("h264", "r")
    frames = []
    for index in (0, 1, 77, 2**23 + 5):
        img = np.full((1080, 1088, 3), 90, np.uint8)
        write_frame_stamp(img, index)
        for nal in enc.encode(img):
            for pkt in dec.parse(b"\x00\x00\x00\x01" + nal):
                frames += [f.to_ndarray(format="bgr24") for f in dec.decode(pkt)]
    for pkt in dec.parse(b""):
        frames += [f.to_ndarray(format="bgr24") for f in dec.decode(pkt)]
    frames += [f.to_ndarray(format="bgr24") for f in dec.decode(None)]
    assert [read_frame_stamp(f) for f in frames] == [0, 1, 77, 2**23 + 5]
    enc.close()


def test_first_access_unit_is_an_idr_with_the_sdp_parameter_sets():
    enc = H264Encoder(1088, 1080)
    nals = enc.encode(np.zeros((1080, 1088, 3), np.uint8))
    kinds = [n[0] & 0x1F for n in nals]
    assert kinds[:2] == [7, 8] and 5 in kinds
    sps, pps = (base64.b64decode(p) for p in parameter_sets(1088, 1080).split(","))
    assert (sps, pps) == (nals[0], nals[1])  # every session's encoder makes the same SPS/PPS
    enc.close()


def test_fu_a_fragments_reassemble_with_the_clients_depacketiser():
    nal = bytes([0x65]) + bytes(range(256)) * 20
    parts = list(h264_payloads(nal, max_payload=1000))
    assert len(parts) > 1 and all(len(p) <= 1000 for p in parts)
    assert all(p[0] & 0x1F == 28 for p in parts)
    rebuilt = b"".join(extract_payload_from_nal_unit(p) for p in parts)
    assert rebuilt == b"\x00\x00\x00\x01" + nal
    small = bytes([0x41, 1, 2, 3])
    assert list(h264_payloads(small)) == [small]
    assert split_annexb(b"\x00\x00\x00\x01" + nal + b"\x00\x00\x01" + small) == [nal, small]


def test_rtp_sender_report_and_gaze_payload_layout():
    from aiortsp.rtcp.parser import RTCP, SR
    from dpkt.rtp import RTP

    clock = RtpClock(1_800_000_000.25, 1234)
    ts = int(clock.rtp(1_800_000_001.25))
    assert ts == 1234 + 90_000 and clock.time_of(ts) == pytest.approx(1_800_000_001.25)
    sr = RTCP.unpack(sender_report(0xABCDEF01, clock.time_of(ts), ts, 10, 90)).packets[0]
    assert isinstance(sr, SR) and sr.ts == ts and sr.ntp == pytest.approx(1_800_000_001.25, abs=1e-6)
    pkt = RTP(rtp_header(99, 65535, ts, 7) + gaze_payload(512.5, 300.25, True))
    assert (pkt.pt, pkt.seq, pkt.ts, pkt.ssrc) == (99, 65535, ts, 7)
    assert struct.unpack("!ffB", pkt.data) == (512.5, 300.25, 255)


def test_neon_calibration_record_reads_back_as_the_scene_camera():
    cam = CameraModel(np.array([[888.4, 0, 805.1], [0, 888.3, 618.6], [0, 0, 1]]),
                      np.array([-0.13, 0.108, 7e-5, -2e-4, 3.5e-5, 0.17, 0.052, 0.025]),
                      1600, 1200)
    raw = neon_calibration_bytes(cam, serial="abc123")
    assert len(raw) == 803
    back = CameraModel.from_neon_calibration(raw)
    assert np.allclose(back.camera_matrix, cam.camera_matrix)
    assert np.allclose(back.dist_coefs, cam.dist_coefs) and back.serial == "abc123"


def test_control_endpoint_drives_the_world_and_refuses_bad_input():
    with SimulatedDevice(world=SimWorld(blink_rate_hz=0.0)) as sim:
        ctl = SimControl(sim.address, sim.port)
        state = ctl.control(screen_pose={"rvec": [0, 0, 0], "tvec": [0, 0, 900]},
                            target_uv_mm=[10, 20], worn=False)
        assert state["truth"]["target_mm"] == pytest.approx([10, 20, 900])
        assert sim.world.truth()["worn"] is False
        ctl.set_target_mm([5, 5, 1500])
        assert sim.world.truth()["target_uv_mm"] is None
        ctl.control(effects={"implicit_depth": [1500]},
                    wearer={"wearer_id": "w9", "bias_deg": [0.5, 0.5], "noise_deg": 0.1})
        assert sim.world.wearer.wearer_id == "w9" and sim.world.device.z0_mm == 1500
        with pytest.raises(ValueError, match="tvec"):
            ctl.control(screen_pose={"rvec": [0, 0, 0], "tvec": [0, 0]})
        with pytest.raises(ValueError, match="unknown key"):
            ctl.control(colour="red")
        with pytest.raises(ValueError, match="unknown effect"):
            ctl.control(effects={"warp_drive": [1]})
        assert ctl.state()["truth"]["target_mm"] == pytest.approx([5, 5, 1500])
