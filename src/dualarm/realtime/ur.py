"""A Universal Robots arm over RTDE through ``ur_rtde`` (pinned at 1.6.5: its register layout is internal to that version).

:class:`URRobot` follows :class:`~dualarm.realtime.interface.RobotInterface`:
``read_state`` is ``actual_q``, ``actual_qd`` and the controller's
``timestamp``; ``command`` streams ``servoJ``.  Every call is bounded in
time: a closed connection, a refused command or data that stopped coming
(no new ``timestamp`` for ``stale_s``) raises
:class:`~dualarm.realtime.interface.RobotLost` at once, and a robot that is
lost is never asked to do anything again (a command to it could wait for
an answer that never comes): :meth:`close` only lets go of it.

The joints read are brought to the moment they are read: ``q + qd * age``,
where ``age`` is how much older the state is than the freshest one seen
(the controller's timestamp against this machine's clock, the smallest
difference so far taken as no delay, allowed to creep by 50 ppm for the two
clocks' drift; at most ``max_extrapolation_s``).  Two arms read one after
the other, each with its own 500 Hz phase, are then seen at one instant,
and a state that came late (a loaded network or machine) is not taken for
the present.  ``extrapolate=False`` reads them as they came.
"""

from __future__ import annotations

import math
import time

import numpy as np

from dualarm.realtime.interface import RobotLost


def parse_address(url: str, field: str = "robot address") -> str:
    """The host of ``rtde://HOST`` (or a bare HOST); a ConfigError naming ``field`` when there is none."""
    host = url.removeprefix("rtde://")
    if not host or "/" in host or ":" in host:
        from dualarm.errors import ConfigError

        raise ConfigError(f"{url!r}: give rtde://HOST (ur_rtde takes no port: run a second emulator on 127.0.0.2)", field)
    return host


class URRobot:
    """A UR controller at ``host``, streamed at ``period_s`` (s) with servoJ's ``lookahead_s`` (s) and ``gain``.

    ``stale_s``: the longest the controller's timestamp may stand still
    before the robot counts as lost (s).
    """

    def __init__(self, host: str, period_s: float = 0.002, lookahead_s: float = 0.03, gain: float = 300.0, stale_s: float = 0.05, name: str = "",
                 extrapolate: bool = True, max_extrapolation_s: float = 0.02):
        import rtde_control
        import rtde_receive

        self.host = host
        self.name = name or host
        self.period_s = period_s
        self.lookahead_s = lookahead_s
        self.gain = gain
        self.stale_s = stale_s
        self.extrapolate = extrapolate
        self.max_extrapolation_s = max_extrapolation_s
        self._offset: float | None = None  # this machine's clock - the controller's, at the freshest state seen (s)
        self.last_age_s = 0.0
        self.lost: str | None = None
        self.closed = False
        self.recv = None
        try:
            self.recv = rtde_receive.RTDEReceiveInterface(host, 1.0 / period_s)
            self.ctrl = rtde_control.RTDEControlInterface(host, 1.0 / period_s)
        except RuntimeError as exc:
            if self.recv is not None:  # the state stream connected, the control interface did not: let go of it
                try:
                    self.recv.disconnect()
                except RuntimeError:
                    pass
            raise RobotLost(f"{self.name}: could not connect to the UR controller at {host} ({' '.join(str(exc).split())})") from None
        self._stamp = -1.0
        self._stamp_at = time.monotonic()

    def _lose(self, why: str):
        self.lost = f"{self.name} (rtde://{self.host}): {why}"
        return RobotLost(self.lost)

    def read_state(self):
        if self.lost:
            raise RobotLost(self.lost)
        try:
            if not (self.recv.isConnected() and self.ctrl.isConnected()):
                raise self._lose("connection lost")
            q, qd, t = self.recv.getActualQ(), self.recv.getActualQd(), self.recv.getTimestamp()
        except RuntimeError as exc:
            raise self._lose(f"connection lost ({exc})") from None
        now = time.monotonic()
        if t != self._stamp:
            self._stamp, self._stamp_at = t, now
        elif now - self._stamp_at > self.stale_s:
            raise self._lose(f"no data for {1e3 * (now - self._stamp_at):.0f} ms")
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        if q.shape != (6,) or qd.shape != (6,) or not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise self._lose("the controller sent no valid joint state")
        off = now - t
        self._offset = off if self._offset is None else min(off, self._offset + 5e-5 * self.period_s)
        self.last_age_s = min(off - self._offset, self.max_extrapolation_s)
        if self.extrapolate:
            q = q + qd * self.last_age_s
        return q, qd, float(t)

    def wait_new_state(self, timeout_s: float) -> bool:
        """Wait (polling, at most ``timeout_s``) until a state newer than the last one read has arrived; True if one has."""
        if self.lost:
            return False
        end = time.monotonic() + timeout_s
        while True:
            try:
                if self.recv.getTimestamp() != self._stamp:
                    return True
            except RuntimeError:
                return False
            if time.monotonic() >= end:
                return False
            time.sleep(5e-5)

    def command(self, q_target) -> None:
        if self.lost:
            raise RobotLost(self.lost)
        q = [float(v) for v in q_target]
        if not all(math.isfinite(v) for v in q):
            raise ValueError(f"{self.name}: joint target not finite: {q}")
        try:
            if not self.ctrl.isConnected():
                raise self._lose("connection lost")
            ok = self.ctrl.servoJ(q, 0.5, 0.5, self.period_s, self.lookahead_s, self.gain)
        except RuntimeError as exc:
            raise self._lose(f"connection lost ({exc})") from None
        if not ok:
            raise self._lose("servoJ refused (the control script is not running, or a protective stop)")

    def stop(self) -> None:
        """Stop the arm (servoStop: it decelerates at 4 rad/s^2) if the robot is still there; a lost one is left alone."""
        try:
            if not self.lost and not self.closed and self.ctrl.isConnected():
                self.ctrl.servoStop(4.0)
        except RuntimeError:
            pass

    def close(self) -> None:
        """Stop (servoStop, then the control script) if the robot is still there; then disconnect."""
        if self.closed:
            return
        self.stop()
        self.closed = True
        try:
            if not self.lost and self.ctrl.isConnected():
                self.ctrl.stopScript()
        except RuntimeError:
            pass
        for iface in (self.ctrl, self.recv):
            try:
                iface.disconnect()
            except RuntimeError:
                pass
