"""The scene camera's frames for the screen tracker, through the upstream client's public API.

The upstream ``simple.Device`` keeps the newest world frame for whoever calls
``receive_scene_video_frame``. Once armed (by the first gaze or frame call), the
:class:`FramePump` is that caller: in its own thread it takes every frame, hands it to the
tracker, and keeps it for the user's own ``receive_scene_video_frame``, which the drop-in
serves from here with the upstream semantics (the newest frame, or wait for the next one).
Disarming (the user's ``streaming_stop``) stops it pulling, so a stopped stream stays
stopped.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable

from pupil_labs.realtime_api.simple import SimpleVideoFrame

logger = logging.getLogger(__name__)

#: How long one pull waits for a frame (s): also how long a ``streaming_stop`` can wait.
POLL_S = 0.1


class FramePump:
    """Pulls world frames in a background thread while armed.

    Parameters
    ----------
    receive : ``timeout_s → frame or None``: the upstream ``receive_scene_video_frame``.
    on_frame : called with every frame pulled (the tracker's ``submit``); must not block.
    """

    def __init__(self, receive: Callable[[float], SimpleVideoFrame | None],
                 on_frame: Callable[[SimpleVideoFrame], None]) -> None:
        self._receive = receive
        self._on_frame = on_frame
        self._newest: collections.deque[SimpleVideoFrame] = collections.deque(maxlen=1)
        self._new = threading.Event()
        self._cv = threading.Condition()
        self._pulling = threading.Lock()   # held while a pull is in flight
        self._armed = False
        self._closed = False
        self.frames = 0
        self._thread = threading.Thread(target=self._run, name="gazecorr frame pump", daemon=True)
        self._thread.start()

    def arm(self) -> None:
        """Start (or keep) pulling frames."""
        if self._armed:
            return
        with self._cv:
            self._armed = True
            self._cv.notify()

    def disarm(self) -> None:
        """Stop pulling; returns once no pull is in flight (at most :data:`POLL_S`)."""
        with self._cv:
            self._armed = False
        with self._pulling:
            pass

    def receive(self, timeout_seconds: float | None = None) -> SimpleVideoFrame | None:
        """The newest frame not yet received, else wait up to ``timeout_seconds`` for one."""
        try:
            return self._newest.popleft()
        except IndexError:
            self._new.clear()
            if self._new.wait(timeout=timeout_seconds):
                try:
                    return self._newest.popleft()
                except IndexError:  # another reader took it
                    return None
            return None

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._armed and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
            with self._pulling:
                if not self._armed:
                    continue
                try:
                    frame = self._receive(POLL_S)
                except Exception:  # the client is closing or gone: pull again or stop
                    logger.debug("frame pull failed", exc_info=True)
                    time.sleep(POLL_S)
                    frame = None
            if frame is None:
                continue
            self.frames += 1
            self._newest.append(frame)
            self._new.set()
            try:
                self._on_frame(frame)
            except Exception:  # the tracker must never break the stream
                logger.exception("screen tracker rejected a frame")

    def close(self) -> None:
        """Stop the thread (idempotent)."""
        with self._cv:
            self._closed = True
            self._armed = False
            self._cv.notify()
        self._thread.join(timeout=5)
