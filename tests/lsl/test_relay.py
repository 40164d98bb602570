"""``gazecorr lsl-relay`` against ``gazecorr sim-device``, read by a real pylsl inlet on
loopback, the values checked against the sync drop-in on the same device.

The wearer is bias-free and noise-free and the CorNN the analytic oracle (both processes
load it through ``$GAZECORR_CORNN``), so corrected gaze hits the target. The simulated
phone streams each client its own session, so the relay and the drop-in get the same
samples only where the gaze has no noise: the same raw pixel for a target. With the
scene camera unplugged both correct with the same fallback plane — a pure function of the
raw pixel — so their values must be equal, for every target (matched by the raw pixel).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from pupil_gazecorr.core.camera import CameraModel
from pupil_gazecorr.core.geometry import Plane, angular_error_deg, to_angular
from pupil_gazecorr.correction.records import STATUSES

pylsl = pytest.importorskip("pylsl")
pytestmark = pytest.mark.slow
CAMERA = CameraModel.invisible_default()
FALLBACK_MM = 500.0
CODE = {str(s): i for i, s in enumerate(STATUSES)}


@pytest.fixture(scope="module")
def sim_device():
    from pupil_gazecorr.companion import SimControl
    from pupil_gazecorr.companion.process import sim_device_process

    with sim_device_process("--blink-rate", "0") as sim:
        control = SimControl(sim.host, sim.port)
        control.control(wearer={"wearer_id": "bias-free", "noise_deg": 0.0})
        control.set_screen_pose([0.0, math.radians(10), 0.0], [0.0, 0.0, 500.0])
        control.set_target_uv(60.0, -40.0)
        yield sim.host, sim.port, control


def pull(inlet, seconds):
    """(values (N, k), LSL timestamps (N,), local_clock at the end)."""
    rows, stamps = [], []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        chunk, ts = inlet.pull_chunk(timeout=0.5, max_samples=2048)
        rows += chunk
        stamps += ts
    return np.array(rows, dtype=float), np.array(stamps), pylsl.local_clock()


def error_deg(xy, control):
    target = np.array(control.state()["truth"]["target_mm"])
    rays = CAMERA.pixels_to_rays(np.asarray(xy, dtype=float).reshape(-1, 2))
    return angular_error_deg(to_angular(rays), to_angular(np.broadcast_to(target, rays.shape)))


def test_the_relay_publishes_corrected_gaze_and_events_on_lsl(sim_device, oracle_path, tmp_path):
    address, port, control = sim_device
    prefix = f"gazecorr_test_{os.getpid()}"
    env = {**os.environ, "GAZECORR_CORNN": str(oracle_path),
           "GAZECORR_CONFIG_DIR": str(tmp_path / "cfg"), "PYTHONUNBUFFERED": "1"}
    relay = subprocess.Popen([sys.executable, "-m", "pupil_gazecorr", "lsl-relay", "--address",
                              address, "--port", str(port), "--outlet-prefix", prefix,
                              "--time-sync-interval", "3", "--fallback-distance-mm",
                              str(FALLBACK_MM), "--seconds", "120"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    from pupil_gazecorr.simple import Device

    device = Device(address, port, cornn=oracle_path, gaze_slack_s=math.inf,
                    fallback=Plane(np.array([0.0, 0.0, FALLBACK_MM]), np.array([0.0, 0.0, -1.0])))
    ours: dict[tuple[float, float], object] = {}
    stop = threading.Event()

    def collect():
        while not stop.is_set():
            item = device.receive_corrected_gaze(timeout_seconds=1.0)
            if item is not None:
                ours[(item.correction.raw_x, item.correction.raw_y)] = item.correction

    collector = threading.Thread(target=collect, daemon=True)
    collector.start()
    try:
        line = relay.stdout.readline()
        assert "publishing" in line, (line, relay.stderr.read() if relay.poll() is not None else "")
        # a real inlet on loopback resolves the stream by its type (and this run's name: a
        # stream of another test beside it must not satisfy `minimum=1` first)
        found = pylsl.resolve_bypred(f"type='Gaze' and name='{prefix}_Gaze'", minimum=1,
                                     timeout=15)
        assert found, "no Gaze stream of ours resolved"
        info = found[0]
        assert info.name() == f"{prefix}_Gaze" and info.type() == "Gaze"
        assert info.channel_count() == 9 and info.source_id().endswith("_Gaze")
        gaze_inlet = pylsl.StreamInlet(info, max_buflen=60)
        events = pylsl.resolve_bypred(f"type='Event' and name='{prefix}_Event'", minimum=1,
                                      timeout=15)
        assert events, "no Event stream of ours resolved"
        event_inlet = pylsl.StreamInlet(events[0])
        gaze_inlet.open_stream(timeout=10)
        event_inlet.open_stream(timeout=10)

        # phase 1: the screen is seen — ≥ 100 samples/s for 5 s, in LSL time, corrected
        values, stamps, clock = pull(gaze_inlet, 8.0)
        assert len(stamps) > 0
        assert abs(clock - stamps[-1]) < 2.0, "timestamps are not in LSL time"
        window = stamps[stamps >= stamps[-1] - 5.0]
        print(f"LSL: {len(window)} samples in the last 5 s of LSL time "
              f"({len(window) / 5.0:.1f}/s); {len(stamps)} in all")
        assert len(window) / 5.0 >= 100
        # corrected with the tracked pose (fresh, or older than fresh_s on a busy machine)
        posed = (values[:, 2] == CODE["corrected"]) | (values[:, 2] == CODE["stale_pose"])
        corrected = values[posed]
        assert len(corrected) > 100, np.unique(values[:, 2], return_counts=True)
        assert np.median(error_deg(corrected[:, :2], control)) < 0.5
        assert np.median(error_deg(corrected[:, 3:5], control)) > 3.0   # the raw channels
        both = [(row, ours[(row[3], row[4])]) for row in corrected if (row[3], row[4]) in ours]
        ours_corrected = [(row, rec) for row, rec in both
                          if str(rec.status) in ("corrected", "stale_pose")]
        assert len(ours_corrected) > 50
        dx = np.array([[row[0] - rec.x, row[1] - rec.y] for row, rec in ours_corrected])
        print(f"tracked: {len(ours_corrected)} samples matched; |Δ| median "
              f"{np.median(np.abs(dx)):.4f} px, max {np.abs(dx).max():.4f} px (separate poses)")
        assert np.median(np.abs(dx)) < 0.5

        # phase 2: scene camera unplugged — both on the fallback plane: equal values
        control.fault("unplug_scene_camera")
        time.sleep(2.5)   # the last pose ages beyond max_age_s (1 s) in both
        matched, raws = 0, set()
        for uv in ((60.0, -40.0), (-120.0, 50.0), (100.0, 80.0)):
            control.set_target_uv(*uv)
            time.sleep(0.5)
            values, _, _ = pull(gaze_inlet, 1.5)
            for row in values[values[:, 2] == CODE["fallback_plane"]]:
                rec = ours.get((row[3], row[4]))
                if rec is None:
                    continue
                assert str(rec.status) == "fallback_plane"
                assert (row[0], row[1], row[5], row[8]) == (rec.x, rec.y, rec.distance_mm,
                                                            rec.uncertainty_deg)
                matched += 1
                raws.add((row[3], row[4]))
        print(f"fallback plane: {matched} samples at {len(raws)} gaze points equal to the "
              f"drop-in's")
        assert matched > 200 and len(raws) >= 3

        # events: the relay's time-sync events, and one of ours, come back on the Event outlet
        device.send_event("gazecorr test event")
        names, t_end = [], time.monotonic() + 15
        while time.monotonic() < t_end and not ({"gazecorr test event"} <= set(names)
                                                and any(n.startswith("lsl.time_sync.") for n in names)):
            sample, _ = event_inlet.pull_sample(timeout=0.5)
            if sample:
                names.append(sample[0])
        assert "gazecorr test event" in names, names
        assert any(n.startswith("lsl.time_sync.") for n in names), names
    finally:
        control.fault("clear")
        stop.set()
        collector.join(timeout=5)
        device.close()
        relay.send_signal(signal.SIGINT)
        try:
            out, err = relay.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            relay.kill()
            out, err = relay.communicate()
    assert relay.returncode == 0, err
    assert "published" in out and "gaze samples" in out, (out, err)
