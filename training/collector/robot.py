"""The UR5e through the unmodified ``ur_rtde`` client: connect, move, recover, reconnect.

Moves are asynchronous ``moveL`` calls polled every few milliseconds, so Ctrl-C stops the
robot (``stopL``) instead of leaving it running; a move that fails returns a status, it
never raises. Protective stops are recovered the way the controller demands (wait at least
5 s, an operator's confirmation, unlock, re-upload the control script); an emergency stop
raises :class:`EmergencyStop`; a lost connection is re-established with exponential backoff.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from pupil_gazecorr.core.errors import GazeCorrError

from . import kinematics as kin

MIN_PSTOP_WAIT_S = 5.0   # the controller refuses to unlock earlier; never shorten it
POSITION_TOLERANCE_M = 0.001
ROTATION_TOLERANCE_RAD = np.radians(0.2)
STALE_S = 0.5            # no new RTDE data for this long: the connection is gone


class EmergencyStop(RuntimeError):
    """The robot is emergency-stopped: the run must end (resumable)."""


class RobotUnavailable(GazeCorrError, RuntimeError):
    """The controller cannot be reached (after the reconnect attempts); CLIs print one line."""


class MoveResult(NamedTuple):
    ok: bool
    status: str          # "ok" | "protective_stop" | "disconnected" | "failed"
    detail: str = ""


class Robot:
    """A UR controller session.

    Parameters
    ----------
    host : str
        Controller address (the simulation: a 127.x.y.z address).
    frequency : float
        RTDE rate for both interfaces (125 Hz is plenty for point-to-point moves).
    log : callable(str), optional
        Event log (the collector writes these to its events file).
    """

    def __init__(self, host: str, frequency: float = 125.0, log: Callable[[str], None] | None = None,
                 reconnect_attempts: int = 6, backoff_s: float = 0.5) -> None:
        self.host = host
        self.frequency = frequency
        self.log = log or (lambda m: None)
        self.reconnect_attempts = reconnect_attempts
        self.backoff_s = backoff_s
        self.c = self.r = self.db = None

    # --- connection -------------------------------------------------------------------
    def connect(self) -> Robot:
        import dashboard_client
        import rtde_control
        import rtde_receive

        self.db = dashboard_client.DashboardClient(self.host)
        self.db.connect()
        mode = self.db.robotmode()
        if "RUNNING" not in mode:
            raise RobotUnavailable(f"robot at {self.host} is not ready ({mode}); power it on and "
                                   "release the brakes on the teach pendant first")
        self.r = rtde_receive.RTDEReceiveInterface(self.host, self.frequency)
        for k in range(6):
            try:
                self.c = rtde_control.RTDEControlInterface(self.host, self.frequency)
                break
            except RuntimeError as exc:
                # a session that just ended may still hold the input registers for a moment
                if "already in use" not in str(exc) or k == 5:
                    raise
                self.log("RTDE input registers still held by the previous session; retrying")
                time.sleep(0.5)
        self.log(f"connected to {self.host} ({self.db.polyscopeVersion()})")
        return self

    def close(self) -> None:
        # stopScript on a dead connection would make ur_rtde try to reconnect inside the call
        if self.c is not None and self.healthy():
            try:
                self.c.stopScript()
            except RuntimeError:
                pass
        for iface in (self.c, self.r):
            if iface is not None:
                try:
                    iface.disconnect()
                except RuntimeError:
                    pass
        if self.db is not None:
            try:
                self.db.disconnect()
            except RuntimeError:
                pass
        self.c = self.r = self.db = None

    def reconnect(self) -> None:
        """Drop and re-create every interface, waiting 0.5, 1, 2, … s between attempts."""
        last = None
        for k in range(self.reconnect_attempts):
            try:
                self.close()
            except Exception:  # noqa: BLE001 - a half-dead client may throw anything here
                pass
            time.sleep(self.backoff_s * 2 ** k)
            try:
                self.connect()
                self.log(f"reconnected after {k + 1} attempt(s)")
                return
            except RuntimeError as exc:
                last = exc
                self.log(f"reconnect attempt {k + 1} failed: {exc}")
        raise RobotUnavailable(f"controller {self.host} unreachable after "
                               f"{self.reconnect_attempts} attempts: {last}")

    def healthy(self) -> bool:
        """Both RTDE links are up and the controller's timestamp is advancing."""
        try:
            if not (self.c.isConnected() and self.r.isConnected()):
                return False
            ts = self.r.getTimestamp()
            t0 = time.monotonic()
            while time.monotonic() - t0 < STALE_S:
                time.sleep(2.0 / self.frequency)
                if self.r.getTimestamp() != ts:
                    return True
            return False
        except RuntimeError:
            return False

    def within_safety_limits(self, pose) -> bool:
        """The controller's own verdict on a pose (its safety planes and limits)."""
        return bool(self.c.isPoseWithinSafetyLimits([float(x) for x in pose]))

    def set_payload(self, mass_kg: float, cog_m) -> bool:
        """Payload, and the TCP at the flange: plan poses are flange poses whatever TCP the
        pendant has active (the rig carries the screen's offset)."""
        ok = self.c.setPayload(float(mass_kg), [float(x) for x in cog_m])
        return bool(ok and self.c.setTcp([0.0] * 6))

    # --- state ---------------------------------------------------------------------------
    def pose(self) -> np.ndarray:
        return np.asarray(self.r.getActualTCPPose(), dtype=np.float64)

    def emergency_stopped(self) -> bool:
        return bool(self.r.isEmergencyStopped())

    def protective_stopped(self) -> bool:
        return bool(self.r.isProtectiveStopped())

    def at(self, target) -> tuple[bool, float, float]:
        """Whether the actual TCP pose matches ``target``: (ok, position error m, angle rad)."""
        p = self.pose()
        dp = float(np.linalg.norm(p[:3] - np.asarray(target)[:3]))
        da = kin.rotation_angle(p, target)
        return dp <= POSITION_TOLERANCE_M and da <= ROTATION_TOLERANCE_RAD, dp, da

    # --- moving ---------------------------------------------------------------------------
    def move(self, target, speed: float, acceleration: float, timeout_s: float = 120.0) -> MoveResult:
        """Asynchronous moveL to ``target``, polled; Ctrl-C stops the robot and re-raises."""
        target = [float(x) for x in target]
        if not self.c.moveL(target, speed, acceleration, True):
            return self._why_failed("moveL refused")
        t0 = time.monotonic()
        try:
            time.sleep(0.02)
            last_ts, last_change = None, time.monotonic()
            while True:
                # a dead link leaves the client's state frozen: watch the controller's clock
                ts = self.r.getTimestamp()
                if ts != last_ts:
                    last_ts, last_change = ts, time.monotonic()
                elif time.monotonic() - last_change > STALE_S or not (
                        self.c.isConnected() and self.r.isConnected()):
                    return MoveResult(False, "disconnected", "no data from the controller")
                if self.emergency_stopped():
                    raise EmergencyStop("emergency stop during a move")
                if self.protective_stopped():
                    return MoveResult(False, "protective_stop", "protective stop during the move")
                if not self.c.isProgramRunning():
                    return self._why_failed("control script stopped during the move")
                if not self.c.getAsyncOperationProgressEx().isAsyncOperationRunning():
                    break
                if time.monotonic() - t0 > timeout_s:
                    self.c.stopL(0.5)
                    return MoveResult(False, "failed", f"move did not finish in {timeout_s} s")
                time.sleep(0.01)
        except KeyboardInterrupt:
            self.c.stopL(0.5)
            self.log("interrupted: robot stopped (stopL)")
            raise
        return MoveResult(True, "ok")

    def _why_failed(self, what: str) -> MoveResult:
        # the two RTDE streams update a few ms apart; the dashboard's answer is authoritative
        time.sleep(2.5 / self.frequency)
        try:
            safety = self.db.safetystatus()
        except RuntimeError:
            safety = ""
        if self.emergency_stopped() or "EMERGENCY" in safety:
            raise EmergencyStop(f"{what}: emergency stop")
        if self.protective_stopped() or "PROTECTIVE_STOP" in safety:
            return MoveResult(False, "protective_stop", what)
        return MoveResult(False, "failed", what)

    def settle(self, settle_s: float, timeout_s: float = 5.0) -> bool:
        """Wait ``settle_s`` then until the controller reports the arm steady."""
        time.sleep(settle_s)
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if self.c.isSteady():
                return True
            time.sleep(0.02)
        return False

    def ensure_script(self) -> None:
        """Re-upload the control script if it is not running (after a failed move)."""
        if not self.c.isProgramRunning():
            self.c.reuploadScript()
            t0 = time.monotonic()
            while not self.c.isProgramRunning():
                if time.monotonic() - t0 > 5.0:
                    raise RobotUnavailable("control script did not start after re-upload")
                time.sleep(0.01)
            self.log("control script re-uploaded")

    def recover_protective_stop(self, confirm: Callable[[str], bool],
                                min_wait_s: float = MIN_PSTOP_WAIT_S, attempts: int = 10) -> bool:
        """Wait, ask the operator, unlock, re-upload the script. False if declined or refused."""
        t_stop = time.monotonic()
        self.log("protective stop detected")
        message = ("Protective stop. Inspect the cause (wearer, cables, collisions) before going on. "
                   "Unlock and continue?")
        if not confirm(message):
            self.log("operator declined to unlock")
            return False
        wait = max(MIN_PSTOP_WAIT_S, min_wait_s) - (time.monotonic() - t_stop)
        if wait > 0:
            self.log(f"waiting {wait:.1f} s before unlocking (controller rule: ≥ {MIN_PSTOP_WAIT_S:g} s)")
            time.sleep(wait)
        for _ in range(attempts):
            try:
                self.db.unlockProtectiveStop()
                break
            except (RuntimeError, ValueError) as exc:  # pybind maps std::logic_error to RuntimeError
                self.log(f"unlock refused ({exc}); retrying")
                time.sleep(1.0)
        else:
            return False
        self.db.closeSafetyPopup()
        time.sleep(2.5 / self.frequency)
        if self.protective_stopped():
            self.log("still protective-stopped after unlock")
            return False
        self.ensure_script()
        self.log(f"protective stop recovered after {time.monotonic() - t_stop:.1f} s")
        return True
