"""The drop-in ``Device``: ``pupil_labs.realtime_api.simple.Device`` whose gaze comes back
corrected, no sample lost, nothing left running at exit.

:class:`Device` subclasses the original, so every method and property works as before;
the gaze-returning calls (:meth:`Device.receive_gaze_datum`,
:meth:`Device.receive_matched_scene_video_frame_and_gaze`,
:meth:`Device.receive_matched_scene_and_eyes_video_frames_and_gaze`, and the matched
scene-and-audio call) return the *same types* with ``x``, ``y`` corrected.
:meth:`Device.receive_corrected_gaze` returns the datum together with its
:class:`~pupil_gazecorr.correction.records.CorrectionRecord`; for the upstream calls the
record is :attr:`Device.last_correction` and :meth:`Device.correction_for`; the raw datum
is :meth:`Device.raw_gaze_for`.

How the live path runs
----------------------
- **Gaze** for ``receive_gaze_datum`` / ``receive_corrected_gaze`` is read by the drop-in
  itself, in a daemon thread (:mod:`pupil_gazecorr.realtime_api.background`), every datum
  corrected there as it arrives (against the pose of that moment), and handed out by a
  :class:`~.delivery.GazeDelivery`: the datum the original would return had it arrived on
  time, so a burst (a busy machine, a decoded video frame) loses nothing; a script
  slower than the stream gets the newest datum, as from the original.
- **The screen pose** comes from the scene stream, read and estimated in a child process
  while streamed gaze is being read (:mod:`pupil_gazecorr.realtime_api.scene`: the newest
  frame each time, so no interpreter lock is taken from the script; a custom
  ``pose_estimator`` runs in a daemon thread here). Poses may be skipped, gaze never is.
  The child starts with the first streamed gaze, not at connect: a script that only reads
  status, events or other sensors starts none.
- **Matched items** are the original's (its own streams), corrected with the pose of
  *their* frame, estimated in the calling thread. A script that reads only matched items
  decodes each frame once, as with the original: the drop-in opens no scene stream of its
  own for it (a second decode and a pose process cost a 2-core machine a third of its
  frame rate).
- Nothing started here holds the device: a device the script never closes is collected and
  closed as the original is (its ``__del__``), so the interpreter exits. One the script
  still holds when its main thread ends — it ended with an exception, or holds the device
  in a cycle — is closed then, once no thread of the script's own is left (the original
  would keep the interpreter alive forever: its thread is not a daemon).

Choices, in order of preference (:func:`pupil_gazecorr.correction.assembly.assemble_correction`)
------------------------------------------------------------------------------------------
- the glasses: the status's hardware version ("1" Pupil Invisible, "2" Neon;
  :attr:`Device.glasses`); glasses it cannot tell get correction disabled with a reason;
- wearer profile: the ``profile`` argument (a Profile, a name or a path), else
  ``$GAZECORR_PROFILE``, else none (ρ = 0);
- intrinsics: the ``scene_camera`` argument (a ``scene_camera.json`` path or a
  ``CameraModel``), else ``get_calibration()`` on Neon, else the glasses' defaults; a
  profile calibrated through other intrinsics (its ``intrinsics_source``) gets a
  ``RuntimeWarning`` (:attr:`Device.intrinsics_check`);
- marker layout: the ``layout`` argument (a MarkerLayout or a layout JSON path), else
  ``$GAZECORR_LAYOUT``, else ``MarkerLayout.default()``;
- CorNN: the ``cornn`` argument, else ``$GAZECORR_CORNN``, else the bundled model of the
  connected glasses; glasses without bundled models get correction disabled with a reason
  that says so, never another device's models.

What the assembly chose is :attr:`Device.correction_choices`; what it warned about is
also :attr:`Device.correction_warnings`.

The Companion app's own gaze offset
-----------------------------------
The Companion app can apply a constant pixel offset (its "offset correction") to the gaze
it streams. The plugin's ρ replaces it: keep the app's offset at 0. If it is not 0,
declare it (``companion_offset_px=(dx, dy)``) and the plugin subtracts it before
correcting, so nothing is corrected twice. The realtime API does not report it.

When correction is impossible (no CorNN installed, Neon calibration unreadable) the
device still works: gaze passes through raw, with status ``"disabled"`` and a warning.
Gaze types without ``x``/``y`` (``DualMonocularGazeData``) pass through untouched.
"""

from __future__ import annotations

import sys
import threading
import time
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

from pupil_labs.realtime_api import simple as _orig
from pupil_labs.realtime_api.models import SensorName
from pupil_labs.realtime_api.simple import MatchedGazeEyesSceneItem, MatchedItem, SimpleVideoFrame
from pupil_labs.realtime_api.simple.models import MatchedSceneAudioItem
from pupil_labs.realtime_api.streaming.gaze import GazeDataType, receive_gaze_data

from ..core.camera import CameraModel
from ..core.device import device_spec
from ..core.geometry import Plane
from ..correction.corrector import ModelSource
from ..correction.profiles import Profile
from ..realtime_api.background import BackgroundStream
from ..realtime_api.live import CorrectionSurface, LiveCorrection
from ..realtime_api.records import CorrectedGaze
from ..realtime_api.scene import SceneFeed, scene_pose_feed
from ..screen.layout import MarkerLayout
from ..screen.pose import PoseLike
from ..screen.tracker import Estimator
from .delivery import DEFAULT_SLACK_S, GazeDelivery

G = TypeVar("G")
_GAZE = SensorName.GAZE.value
#: How often a waiting gaze call looks at the status again (a sensor back, a moved stream).
STATUS_RECHECK_S = 1.0
_WORLD = SensorName.WORLD.value


#: the drop-in devices not closed yet (closed at exit: see :func:`_close_left_open_at_exit`)
_OPEN: weakref.WeakSet[Device] = weakref.WeakSet()
_watchdog: list[threading.Thread] = []
_watchdog_lock = threading.Lock()


def _close_left_open_at_exit() -> None:
    """Once the script's main thread has finished, close the devices it left open — as soon
    as no thread of the script's own is left that may still use them.

    The original's background thread is not a daemon and ends only when its device is
    closed or collected; a script that ends with an exception, or holds its device in a
    cycle, therefore never exits with the original. Here it does: once the main thread is
    done and every other non-daemon thread alive is a device's own, they are closed.
    """
    threading.main_thread().join()
    me = threading.current_thread()
    while True:
        devices = list(_OPEN)
        theirs = {getattr(d, "_auto_update_thread", None) for d in devices}
        others = [t for t in threading.enumerate()
                  if t is not me and not t.daemon and t.is_alive() and t not in theirs
                  and t is not threading.main_thread()]
        if not others:
            break
        others[0].join()   # a thread of the script's own may still use its devices
    for device in devices:
        try:
            device.close()
        except Exception:  # closing at exit: nothing left to report to
            pass


def _watch(device: Device) -> None:
    _OPEN.add(device)
    with _watchdog_lock:
        if not _watchdog:
            # Not a daemon: the interpreter joins it before it finalizes, so the close runs
            # to its end. A daemon watcher was cut off mid-close once the last script
            # thread had ended, while our gaze and pose threads were still inside
            # onnxruntime or OpenCV, and a thread stopped there aborts the process
            # ("terminate called without an active exception"). It never outlives the
            # script: it waits for the main thread and the script's own threads only.
            t = threading.Thread(target=_close_left_open_at_exit, daemon=False,
                                 name="gazecorr close at exit")
            t.start()
            _watchdog.append(t)


class _Queued(NamedTuple):
    """A datum as it arrived, corrected then, under the profile epoch it was corrected in."""
    epoch: int
    datum: Any
    corrected: CorrectedGaze[Any]


def _gaze_sink(live: LiveCorrection, delivery: GazeDelivery[_Queued]) -> Callable[[Any], None]:
    """What the gaze thread does with each datum: correct it, hand it on (no device held)."""
    correct, put = live.correct, delivery.put

    def on_gaze(datum: Any) -> None:
        epoch = live.profile_epoch   # read first: a profile set meanwhile re-corrects it
        put(_Queued(epoch, datum, correct(datum)), datum.timestamp_unix_seconds)

    return on_gaze


class Device(CorrectionSurface, _orig.Device):
    """``pupil_labs.realtime_api.simple.Device`` whose gaze comes back corrected.

    Parameters
    ----------
    address, port, full_name, dns_name, start_streaming_by_default, suppress_decoding_warnings
        As the original.
    profile : Profile, str or Path, optional
        Wearer profile (default ``$GAZECORR_PROFILE``, else ρ = 0).
    scene_camera : str, Path or CameraModel, optional
        The unit's ``scene_camera.json`` (default: Neon's calibration, else Invisible defaults).
    cornn : str, Path or OnnxModel, optional
        Default: ``$GAZECORR_CORNN`` if set, else the bundled CorNN.
    layout : MarkerLayout, str or Path, optional
        The screen's marker layout.
    fallback : Plane or pose, optional
        Plane used when no fresh pose is known (status ``fallback_plane``).
    companion_offset_px : (float, float)
        The Companion app's own gaze offset, if it is not 0 (subtracted before correcting).
    track_screen : bool
        Track the screen in the background from the scene stream (default True).
    pose_estimator : callable, optional
        ``(bgr_image, timestamp_ns) → pose``; default: a ``screen.PoseEstimator`` with
        ``layout`` (frames in order, searched around the last pose).
    fresh_s, max_age_s : float
        Pose ageing (see :class:`~pupil_gazecorr.correction.corrector.GazeCorrector`).
    gaze_slack_s : float
        How far behind the gaze stream the script may fall before ``receive_gaze_datum``
        hands it the newest datum instead of the next, as the original does (default
        0.01 s; ``float("inf")``: every datum, in order). See :mod:`.delivery`.
    """

    def __init__(self, address: str, port: int, full_name: str | None = None,
                 dns_name: str | None = None, start_streaming_by_default: bool = False,
                 suppress_decoding_warnings: bool = True, *,
                 profile: Profile | str | Path | None = None,
                 scene_camera: CameraModel | str | Path | None = None, cornn: ModelSource = None,
                 layout: MarkerLayout | str | Path | None = None,
                 fallback: Plane | PoseLike | None = None,
                 companion_offset_px: tuple[float, float] = (0.0, 0.0),
                 track_screen: bool = True, pose_estimator: Estimator | None = None,
                 fresh_s: float = 0.2, max_age_s: float = 1.0,
                 gaze_slack_s: float = DEFAULT_SLACK_S) -> None:
        self._live = LiveCorrection(
            profile=profile, scene_camera=scene_camera, cornn=cornn, layout=layout,
            fallback=fallback, companion_offset_px=companion_offset_px,
            track_screen=track_screen, pose_estimator=pose_estimator, fresh_s=fresh_s,
            max_age_s=max_age_s)
        self._delivery: GazeDelivery[_Queued] = GazeDelivery(gaze_slack_s)
        self._gaze_feed: BackgroundStream[Any] | None = None
        self._scene_feed: SceneFeed | None = None
        self._matching = threading.local()   # .active: inside a matched call (this thread)
        super().__init__(address, port, full_name=full_name, dns_name=dns_name,
                         start_streaming_by_default=start_streaming_by_default,
                         suppress_decoding_warnings=suppress_decoding_warnings)
        _watch(self)   # from here on its thread runs: closed at exit if the script does not
        try:
            self._live.setup(self.version_glasses, self._device_camera, stacklevel=3)
            self._gaze_feed = BackgroundStream(receive_gaze_data,
                                               _gaze_sink(self._live, self._delivery),
                                               "gazecorr gaze")
            tracker = self._live.tracker
            if tracker is not None:   # its pose process starts with the first streamed gaze
                self._scene_feed = scene_pose_feed(tracker,
                                                   in_process=self._live.custom_estimator)
            if start_streaming_by_default:
                self._read_gaze()
        except BaseException:   # Ctrl-C while setting up: leave nothing running
            self.close()
            raise

    def _device_camera(self) -> CameraModel:
        if self.version_glasses == "2":  # Neon: the module's own calibration
            return CameraModel.from_realtime_calibration(self.get_calibration())
        return device_spec("invisible").default_camera()

    # --- the streams the drop-in reads itself ---------------------------------------------
    def _read_gaze(self, scene_too: bool = True) -> None:
        """Read gaze (and the scene, for the pose) in the background, following the status:
        a stream whose sensor went away stops; one that is back, or moved, restarts."""
        feed = self._gaze_feed
        if feed is None:
            return
        gaze = self.gaze_sensor()
        if gaze is not None and gaze.connected and gaze.url:
            feed.start(gaze.url)
        scene = self._scene_feed
        if scene is not None and scene_too:
            world = self.world_sensor()
            if world is not None and world.connected and world.url:
                scene.start(world.url)
            else:
                scene.stop()

    def _stop_reading(self, stream_name: str | None) -> None:
        if stream_name in (None, _GAZE) and self._gaze_feed is not None:
            self._gaze_feed.stop()
            self._delivery.reset()
        if stream_name in (None, _GAZE, _WORLD) and self._scene_feed is not None:
            self._scene_feed.stop()

    @property
    def gaze_delivery(self) -> GazeDelivery[_Queued]:
        """The gaze hand-out: its counts (``received``, ``delivered``, ``superseded``)."""
        return self._delivery

    # --- the original API, corrected ----------------------------------------------------
    def receive_corrected_gaze(self, timeout_seconds: float | None = None
                               ) -> CorrectedGaze[GazeDataType] | None:
        """The next gaze datum, corrected, with its record (None on timeout).

        A datum of a type without ``x``, ``y`` (``DualMonocularGazeData``) comes back as it
        is, never corrected, with an ``invalid_gaze`` record of NaN pixels.
        """
        deadline = None if timeout_seconds is None else time.monotonic() + timeout_seconds
        while True:
            # the status may change while we wait (a sensor back, a new URL): look again
            self._read_gaze()
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            queued = self._delivery.get(STATUS_RECHECK_S if left is None
                                        else min(left, STATUS_RECHECK_S))
            if queued is not None:
                item = queued.corrected
                if queued.epoch != self._live.profile_epoch:   # set_profile since it came
                    item = self._live.correct(queued.datum)
                self._live.remember(item)
                return item
            if left is not None and left <= STATUS_RECHECK_S:
                return None

    def receive_gaze_datum(self, timeout_seconds: float | None = None) -> GazeDataType | None:
        """As the original; ``x``, ``y`` corrected (see :attr:`last_correction`); no datum
        lost to a burst (see :mod:`.delivery`)."""
        item = self.receive_corrected_gaze(timeout_seconds)
        return None if item is None else item.gaze

    def _receive_matched(self, receive: Callable[[float | None], Any],
                         timeout_seconds: float | None) -> Any:
        """The original's matched call; the streams it starts do not start the drop-in's
        own scene reading: the script's own frames give the pose (see :meth:`streaming_start`)."""
        self._matching.active = True
        try:
            return receive(timeout_seconds)
        finally:
            self._matching.active = False

    def _correct_matched(self, gaze: G, frame: SimpleVideoFrame | None) -> G:
        pose = None
        tracker = self._live.tracker
        if frame is not None and tracker is not None:
            pose = tracker.pose_for_frame(frame.bgr_pixels, frame.timestamp_unix_ns)
        item = self._live.correct(gaze, pose)
        self._live.remember(item)
        return item.gaze

    def receive_matched_scene_video_frame_and_gaze(self, timeout_seconds: float | None = None
                                                   ) -> MatchedItem | None:
        """As the original; the gaze corrected against the pose in *that* frame."""
        item = self._receive_matched(super().receive_matched_scene_video_frame_and_gaze, timeout_seconds)
        if item is None:
            return None
        return item._replace(gaze=self._correct_matched(item.gaze, item.frame))

    def receive_matched_scene_and_eyes_video_frames_and_gaze(
            self, timeout_seconds: float | None = None) -> MatchedGazeEyesSceneItem | None:
        """As the original; the gaze corrected against the pose in the scene frame."""
        item = self._receive_matched(
            super().receive_matched_scene_and_eyes_video_frames_and_gaze, timeout_seconds)
        if item is None:
            return None
        return item._replace(gaze=self._correct_matched(item.gaze, item.scene))

    def receive_matched_scene_video_frame_and_audio(self, timeout_seconds: float | None = None
                                                    ) -> MatchedSceneAudioItem | None:
        """As the original; its gaze (if any) corrected against the pose in the frame."""
        item = self._receive_matched(super().receive_matched_scene_video_frame_and_audio, timeout_seconds)
        if item is None or getattr(item, "gaze", None) is None:
            return item
        return item._replace(gaze=self._correct_matched(item.gaze, item.frame))

    def streaming_start(self, stream_name: str) -> None:
        """As the original; starting gaze (or every stream) also starts the drop-in's own
        gaze and scene reading — the scene only where the script reads streamed gaze: a
        matched call that starts the streams brings its own frames, posed as they come, so
        no second scene stream is decoded for it (the first streamed gaze call starts it)."""
        super().streaming_start(stream_name)
        if stream_name in (None, _GAZE):
            self._read_gaze(scene_too=not getattr(self._matching, "active", False))

    def streaming_stop(self, stream_name: str | None = None) -> None:
        """As the original; it also stops the drop-in's own reading of that stream (the
        scene with it: a stopped scene stream stays stopped until the next gaze call)."""
        self._stop_reading(stream_name)
        super().streaming_stop(stream_name)

    @property
    def is_currently_streaming(self) -> bool:
        """As the original; also True while the drop-in reads gaze for the script."""
        feed = getattr(self, "_gaze_feed", None)
        return bool(super().is_currently_streaming or (feed is not None and feed.running))

    def close(self) -> None:
        """As the original; also ends the drop-in's streams and the screen tracker."""
        _OPEN.discard(self)
        closing: list[Callable[[], None]] = []
        for name in ("_gaze_feed", "_scene_feed"):
            feed = getattr(self, name, None)
            setattr(self, name, None)
            if feed is not None:
                closing.append(feed.close)
        live = getattr(self, "_live", None)
        # once: a second close (the original's __del__, at exit) has nothing left to end
        tracker = None if live is None or self.__dict__.get("_tracker_closed") else live.tracker
        if tracker is not None:
            self._tracker_closed = True
            closing.append(tracker.close)
        # each waits for its own thread or process: together, not one after the other —
        # except while the interpreter finalizes (the original's __del__ at exit), where a new
        # thread's start() never returns
        enders = []
        for close in closing:
            if sys.is_finalizing() or len(closing) == 1:
                close()
                continue
            t = threading.Thread(target=close, name="gazecorr closing", daemon=True)
            try:
                t.start()
                enders.append(t)
            except RuntimeError:   # the interpreter is finalizing: no new threads
                close()
        if getattr(self, "_event_manager", None) is not None:
            super().close()
        for t in enders:
            t.join()
