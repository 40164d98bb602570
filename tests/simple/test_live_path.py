"""The sync drop-in's live path: every datum reaches the script, nothing it starts keeps
the interpreter alive.

- with ``gaze_slack_s=inf`` (every datum, in order) the script gets every sample the
  simulated device sent — contiguous 5 ms steps — while a pure-Python thread holds the GIL
  and the scene stream is decoded and posed in the background;
- a device the script forgets is freed by reference counting alone (nothing the drop-in
  starts holds it), and its threads end;
- scripts that never close their device, that end with an exception, or hold it in a cycle,
  exit; a script's own non-daemon thread can still use the device after the main thread
  ended.
"""

from __future__ import annotations

import gc
import math
import subprocess
import sys
import textwrap
import threading
import time
import weakref

import numpy as np
import pytest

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


def test_every_datum_reaches_the_script_while_another_thread_holds_the_gil(sim, oracle_path,
                                                                          config_dir):
    dev = Device(sim.address, sim.port, cornn=oracle_path, gaze_slack_s=math.inf)
    stop = threading.Event()

    def hog():
        while not stop.is_set():
            sum(i * i for i in range(20000))

    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:   # the pose is known: the scene thread works too
            dev.receive_gaze_datum(timeout_seconds=1)
            if dev.last_correction.status.corrected:
                break
        assert dev.last_correction.status.corrected
        threading.Thread(target=hog, daemon=True).start()
        stamps, statuses = [], set()
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            g = dev.receive_gaze_datum(timeout_seconds=1)
            assert g is not None
            stamps.append(g.timestamp_unix_seconds)
            statuses.add(str(dev.correction_for(g).status))
        steps = np.round(np.diff(stamps) / 0.005).astype(int)
        assert len(stamps) > 300
        assert (steps == 1).all(), f"missing samples: steps {np.unique(steps, return_counts=True)}"
        # every datum carries its status; poses may lag behind the busy GIL (then stale, or
        # none), gaze may not
        assert statuses <= {"corrected", "stale_pose", "no_screen"} and statuses & {
            "corrected", "stale_pose"}
        assert dev.gaze_delivery.superseded == 0
    finally:
        stop.set()
        dev.close()


def test_a_forgotten_device_is_freed_by_reference_counting_and_its_threads_end(sim,
                                                                             oracle_path,
                                                                             config_dir):
    before = set(threading.enumerate())
    dev = Device(sim.address, sim.port, cornn=oracle_path)
    assert dev.receive_gaze_datum(timeout_seconds=10) is not None   # every thread started
    ref = weakref.ref(dev)
    gc.disable()   # no cycle collector: the reference count alone must free it
    try:
        del dev
        assert ref() is None, gc.get_referrers(ref())
    finally:
        gc.enable()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and [t for t in threading.enumerate()
                                           if t not in before and t.is_alive()
                                           and not t.name.startswith("gazecorr close")]:
        time.sleep(0.1)
    left = [t.name for t in threading.enumerate() if t not in before and t.is_alive()
            and not t.name.startswith("gazecorr close")]
    assert not left, left


SCRIPTS = {
    "closed in finally, as the examples do": """
        d = Device(ADDRESS, PORT)
        try:
            print(d.receive_gaze_datum(timeout_seconds=10) is not None)
        finally:
            d.close()   # the original's __del__ closes it again at exit
    """,
    "never closed": """
        d = Device(ADDRESS, PORT)
        print(d.receive_gaze_datum(timeout_seconds=10) is not None)
    """,
    "temporary in a print": """
        print(Device(ADDRESS, PORT))
    """,
    "an uncaught error": """
        d = Device(ADDRESS, PORT)
        d.receive_gaze_datum(timeout_seconds=10)
        raise RuntimeError("the script fails")
    """,
    "held in a cycle": """
        class Holder:
            pass
        h = Holder(); h.d = Device(ADDRESS, PORT); h.d.me = h
        print(h.d.receive_gaze_datum(timeout_seconds=10) is not None)
    """,
    "used by its own thread after the main thread ends": """
        import threading, time
        d = Device(ADDRESS, PORT)
        def worker():
            time.sleep(2.0)
            print("worker got", d.receive_gaze_datum(timeout_seconds=10) is not None, flush=True)
        threading.Thread(target=worker).start()
    """,
}


@pytest.mark.parametrize("case", sorted(SCRIPTS))
def test_a_script_exits(case, sim, oracle_path, tmp_path):
    body = textwrap.dedent(SCRIPTS[case])
    script = tmp_path / "script.py"
    script.write_text("from pupil_gazecorr.simple import Device\n"
                      f"ADDRESS, PORT = {sim.address!r}, {sim.port}\n" + body)
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                       env={**__import__("os").environ, "GAZECORR_CORNN": str(oracle_path)})
    took = time.monotonic() - t0
    print(case, f"{took:.1f} s", p.returncode)
    if case == "an uncaught error":
        assert p.returncode == 1 and "the script fails" in p.stderr
    else:
        assert p.returncode == 0, p.stderr
    if "own thread" in case:
        assert "worker got True" in p.stdout, (p.stdout, p.stderr)


@pytest.mark.slow
def test_a_script_whose_last_thread_reads_gaze_exits_cleanly_every_time(sim, oracle_path, tmp_path):
    # The device is closed at exit once the script's last thread ends. If the interpreter
    # finalized while that close was still stopping our gaze and pose threads (inside
    # onnxruntime or OpenCV), the process aborted — in 6 of 16 runs of this script. Four
    # runs: a race at that rate passes them all one time in six.
    body = textwrap.dedent(SCRIPTS["used by its own thread after the main thread ends"])
    script = tmp_path / "script.py"
    script.write_text("from pupil_gazecorr.simple import Device\n"
                      f"ADDRESS, PORT = {sim.address!r}, {sim.port}\n" + body)
    for run in range(4):
        p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                           timeout=120,
                           env={**__import__("os").environ, "GAZECORR_CORNN": str(oracle_path)})
        assert p.returncode == 0 and "worker got True" in p.stdout, (run, p.returncode, p.stderr)
