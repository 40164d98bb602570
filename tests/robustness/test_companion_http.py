"""The simulated Companion serves its own clients only: a page on another site (DNS
rebinding, a cross-origin ``text/plain`` POST) cannot start a recording, while the real
``pupil_labs.realtime_api`` client on loopback keeps working."""

from __future__ import annotations

import http.client

import pytest

from pupil_gazecorr.companion import SimulatedDevice, SimWorld
from pupil_gazecorr.companion.api import host_allowed


@pytest.fixture(scope="module")
def sim():
    with SimulatedDevice(world=SimWorld(blink_rate_hz=0.0)) as device:
        yield device


def _request(sim, method: str, path: str, headers: dict, body: bytes | None = None):
    conn = http.client.HTTPConnection(sim.address, sim.port, timeout=5)
    try:
        conn.request(method, path, body=body, headers=headers)
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


def _recording(sim) -> bool:
    return sim.phone.recording is not None


@pytest.mark.parametrize("host", ["evil.example:8080", "attacker.test", "", "127.0.0.1.evil.test"])
def test_a_foreign_host_is_refused(sim, host):
    status, _ = _request(sim, "GET", "/api/status", {"Host": host})
    assert status == 403


def test_a_cross_origin_text_plain_post_cannot_start_a_recording(sim):
    own = f"{sim.address}:{sim.port}"
    status, _ = _request(sim, "POST", "/api/recording:start",
                         {"Host": own, "Origin": "http://evil.example",
                          "Content-Type": "text/plain"}, b"")
    assert status == 403
    assert not _recording(sim)
    status, _ = _request(sim, "POST", "/api/event",
                         {"Host": own, "Origin": "null", "Content-Type": "text/plain"},
                         b'{"name": "x"}')
    assert status == 403


def test_the_same_origin_and_a_client_without_origin_are_served(sim):
    own = f"{sim.address}:{sim.port}"
    status, _ = _request(sim, "POST", "/api/event", {"Host": own, "Origin": f"http://{own}",
                                                      "Content-Type": "application/json"},
                         b'{"name": "same-origin"}')
    assert status == 200


def test_the_real_client_on_loopback_still_works(sim):
    from pupil_labs.realtime_api.simple import Device

    device = Device(sim.address, sim.port)
    try:
        assert device.recording_start() and _recording(sim)
        device.recording_cancel()
        assert not _recording(sim)
        assert device.send_event("robustness").name == "robustness"
    finally:
        device.close()


@pytest.mark.parametrize("host,address,ok", [
    ("127.0.0.1:8080", "127.0.0.1", True), ("localhost", "127.0.0.1", True),
    ("[::1]:80", "127.0.0.1", True), ("192.168.1.5:8080", "192.168.1.5", True),
    ("192.168.1.6:8080", "192.168.1.5", False), ("10.0.0.2", "0.0.0.0", True),
    ("rebind.evil.test", "0.0.0.0", False), (None, "127.0.0.1", False)])
def test_host_allowed(host, address, ok):
    assert host_allowed(host, address) is ok
