"""An emulated Universal Robots controller: RTDE (30004), a dashboard subset (29999), a script sink (30003).

Written from the protocol's public description (:mod:`dualarm.realtime.rtde_protocol`)
so that the unmodified ``ur_rtde`` client drives it as it drives a real e-Series
controller.  Its joints are one of our plants stepping in real time at
500 Hz (:class:`~dualarm.realtime.interface.KinematicJoints`: the joint
servos of the simulation).

The control script ``ur_rtde`` uploads to 30003 is not interpreted: the
emulator plays its register protocol instead (``input_int_register_0`` =
the command; 11 servoJ with ``input_double_register_0..5`` = q (rad);
``output_int_register_0`` answers 1 ready, 2 done with a non-streaming
command; 255 stops the script).  It has no authentication, like the real
controller: it binds only the address it is given, loopback unless told.

Threads: one accepting per port, one per connection, one stepping the plant
and publishing the output recipes; :meth:`Emulator.stop` ends them all.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import struct
import threading
import time

import numpy as np

from dualarm.errors import ConfigError
from dualarm.realtime import rtde_protocol as rp

RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT = 30004, 29999, 30003
PERIOD_S = 0.002  # e-Series: 500 Hz
CONTROLLER_VERSION = (5, 11, 1, 108318)
#: command register values of the script's protocol (ur_rtde 1.6.5)
NO_CMD, MOVEJ, SPEEDJ, SERVOJ, SPEED_STOP, SERVO_STOP, STOPJ, WATCHDOG, STOP_SCRIPT = 0, 1, 9, 11, 15, 16, 34, 35, 255
STREAMING = {6, 9, 10, 11, 12, 24, 25, 26, 27, 35, 38, 58, 66, 67, 68, 69, 70, 71}
READY, DONE = 1, 2
#: the most periods the plant takes at once when the emulator was late
CATCH_UP = 50
RUNTIME_STOPPED, RUNTIME_PLAYING = 1, 2
ROBOT_MODE_RUNNING, SAFETY_NORMAL = 7, 1


def check_host(host: str, allow_remote: bool) -> str:
    """``host`` if it is an address this emulator may bind: loopback, or any with ``allow_remote``."""
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        raise ConfigError(f"{host!r} is not an IP address (give one, e.g. 127.0.0.1)", "--host") from None
    if not addr.is_loopback and not allow_remote:
        raise ConfigError(f"{host} is not a loopback address; the emulator has no authentication: pass --allow-remote to bind it", "--host")
    return host


class _Connection:
    """One RTDE client: its recipes and whether it is started."""

    def __init__(self, sock):
        self.sock = sock
        self.out_names: list[str] = []
        self.out_struct = None
        self.out_id = 0
        self.inputs: dict[int, tuple[list[str], struct.Struct]] = {}
        self.started = False
        self.send_lock = threading.Lock()

    def send(self, data: bytes) -> None:
        with self.send_lock:
            self.sock.sendall(data)


class Emulator:
    """An emulated UR at ``host`` whose joints are ``joints`` (``reset(q)``, ``step(q_target)``, ``q``, ``qd``).

    ``start()`` binds the three ports and starts the threads; ``stop()`` ends them.
    """

    def __init__(self, host: str, joints, model: str = "UR5", period_s: float = PERIOD_S, tcp=None, rt_priority: int = 0):
        self.host = host
        self.rt_priority = rt_priority
        self.rt_note: str | None = None  # why the stepping thread is not under SCHED_FIFO, if asked and not granted
        self.joints = joints
        self.model = model
        self.period_s = period_s
        self.tcp = tcp  # q -> (6,) tool pose [x, y, z, rx, ry, rz] (m, rad), or None
        self.lock = threading.Lock()
        self.int_in = np.zeros(48, dtype=np.int64)
        self.dbl_in = np.zeros(48)
        self.int_out = np.zeros(48, dtype=np.int64)
        self.dbl_out = np.zeros(48)
        self.target = np.array(joints.q, dtype=float)
        self.program_running = False
        self.t0 = time.monotonic()
        self.ticks = 0
        self.late_ticks = 0
        self.servo_commands = 0
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._listeners: list[socket.socket] = []
        self._conns: list[_Connection] = []

    # ------------------------------------------------------------ life cycle
    def start(self) -> Emulator:
        for port, handler in ((RTDE_PORT, self._rtde), (DASHBOARD_PORT, self._dashboard), (SCRIPT_PORT, self._script)):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((self.host, port))
            except OSError as exc:
                s.close()
                self.stop()
                raise ConfigError(f"cannot bind {self.host}:{port} ({exc.strerror})", "--host") from None
            s.listen(4)
            s.settimeout(0.1)
            self._listeners.append(s)
            self._spawn(self._accept, s, handler)
        self._spawn(self._step_loop)
        return self

    def stop(self) -> None:
        self._stop.set()
        for s in self._listeners:
            s.close()
        for c in list(self._conns):
            try:
                c.sock.close()
            except OSError:
                pass
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=1.0)

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def _spawn(self, fn, *args) -> None:
        t = threading.Thread(target=fn, args=args, daemon=True)
        self._threads.append(t)
        t.start()

    def _accept(self, listener, handler) -> None:
        while not self._stop.is_set():
            try:
                sock, _ = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(0.2)
            self._spawn(handler, sock)

    # ------------------------------------------------------------ the robot
    def _step_loop(self) -> None:
        """The plant in real time at the controller's rate, then each started client's output recipe.

        Late (a loaded machine), the plant takes every period it missed
        (up to :data:`CATCH_UP` at once): its motion keeps the wall clock's
        time, as a real arm's does; the late periods are counted.
        """
        if self.rt_priority > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(self.rt_priority, 99)))  # this thread only
            except (OSError, AttributeError) as exc:
                self.rt_note = f"SCHED_FIFO not granted ({exc})"
        T = self.period_s
        t0 = time.monotonic()
        while not self._stop.is_set():
            due = int((time.monotonic() - t0) / T) + 1  # periods that have begun
            with self.lock:
                if due - self.ticks > CATCH_UP:  # a stall past catching up: those periods are lost to the plant
                    self.late_ticks += due - self.ticks - CATCH_UP
                    self.ticks = due - CATCH_UP
                steps = max(due - self.ticks, 1)
                self.late_ticks += steps - 1
                for _ in range(steps):
                    self._script_step()
                    self.joints.step(self.target)
                self.ticks += steps
                state = self._snapshot()
            for c in list(self._conns):
                if c.started and c.out_struct is not None:
                    try:
                        c.send(self._pack_outputs(c, state))
                    except OSError:
                        c.started = False
            dt = t0 + self.ticks * T - time.monotonic()
            if dt > 0:
                time.sleep(dt)

    def _script_step(self) -> None:
        """The control script's register protocol (see the module docstring)."""
        if not self.program_running:
            self.int_out[0] = 0
            return
        cmd = int(self.int_in[0])
        if cmd == NO_CMD:
            self.int_out[0] = READY
        elif cmd == STOP_SCRIPT:
            self.program_running = False
            self.target = np.array(self.joints.q)
            self.int_out[0] = 0
        elif cmd == SERVOJ:
            q = self.dbl_in[:6]
            if np.all(np.isfinite(q)):
                self.target = q.copy()
            self.int_out[0] = READY
        elif cmd in STREAMING:
            self.int_out[0] = READY
        else:
            if self.int_out[0] != DONE:
                if cmd in (SERVO_STOP, STOPJ, SPEED_STOP):
                    self.target = np.array(self.joints.q)
                elif cmd == MOVEJ and np.all(np.isfinite(self.dbl_in[:6])):
                    self.target = self.dbl_in[:6].copy()
            self.int_out[0] = DONE

    def _snapshot(self) -> dict:
        q, qd = np.array(self.joints.q), np.array(self.joints.qd)
        return {
            "timestamp": self.ticks * self.period_s,
            "actual_q": q, "actual_qd": qd, "target_q": self.target.copy(),
            "runtime_state": RUNTIME_PLAYING if self.program_running else RUNTIME_STOPPED,
            "robot_status_bits": 0b1 | (0b10 if self.program_running else 0),
            "safety_status_bits": 0b1, "robot_mode": ROBOT_MODE_RUNNING, "safety_mode": SAFETY_NORMAL,
            "safety_status": SAFETY_NORMAL, "speed_scaling": 1.0, "target_speed_fraction": 1.0,
            "joint_mode": [253] * 6,
        }

    def _value(self, name: str, state: dict, typ: str):
        if name in state:
            v = state[name]
        elif name.startswith("output_int_register_"):
            v = int(self.int_out[int(name.rsplit("_", 1)[1]) % 48])
        elif name.startswith("output_double_register_"):
            v = float(self.dbl_out[int(name.rsplit("_", 1)[1]) % 48])
        elif name in ("actual_TCP_pose", "target_TCP_pose") and self.tcp is not None:
            v = self.tcp(state["actual_q" if name.startswith("actual") else "target_q"])
        else:
            v = None
        n = {"VECTOR6D": 6, "VECTOR3D": 3, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}.get(typ, 1)
        if v is None:
            v = [0] * n if n > 1 else (False if typ == "BOOL" else 0)
        return list(v) if n > 1 else v

    def _pack_outputs(self, c: _Connection, state: dict) -> bytes:
        vals = []
        for name, typ in zip(c.out_names, c.out_types):
            v = self._value(name, state, typ)
            vals.extend(v if isinstance(v, list) else [v])
        return rp.package(rp.DATA, bytes([c.out_id]) + c.out_struct.pack(*vals))

    # ------------------------------------------------------------ RTDE
    def _rtde(self, sock) -> None:
        c = _Connection(sock)
        self._conns.append(c)
        n_in = 0
        try:
            while not self._stop.is_set():
                try:
                    kind, payload = rp.read_package(sock)
                except TimeoutError:
                    continue
                if kind == rp.V:
                    c.send(rp.package(rp.V, b"\x01"))
                elif kind == rp.V_CTRL:
                    c.send(rp.package(rp.V_CTRL, struct.pack(">IIII", *CONTROLLER_VERSION)))
                elif kind == rp.OUT_SETUP:
                    # payload[:8]: the frequency asked for; the emulator sends every period (500 Hz)
                    names = rp.names_of(payload[8:])
                    types = [rp.variable_type(n, "output") for n in names]
                    ok = "NOT_FOUND" not in types
                    c.out_id = 1 if ok else 0
                    if ok:
                        c.out_names, c.out_types, c.out_struct = names, types, rp.recipe_struct(types)
                    c.send(rp.package(rp.OUT_SETUP, bytes([c.out_id]) + ",".join(types).encode()))
                elif kind == rp.IN_SETUP:
                    names = rp.names_of(payload)
                    types = [rp.variable_type(n, "input") for n in names]
                    rid = 0
                    if "NOT_FOUND" not in types:
                        n_in += 1
                        rid = n_in
                        c.inputs[rid] = (names, rp.recipe_struct(types), [rp.TYPE_SIZES[t] for t in types])
                    c.send(rp.package(rp.IN_SETUP, bytes([rid]) + ",".join(types).encode()))
                elif kind == rp.START:
                    c.started = c.out_struct is not None
                    c.send(rp.package(rp.START, b"\x01" if c.started else b"\x00"))
                elif kind == rp.PAUSE:
                    c.started = False
                    c.send(rp.package(rp.PAUSE, b"\x01"))
                elif kind == rp.DATA and payload:
                    self._inputs(c, payload)
        except (ConnectionError, OSError, struct.error):
            pass
        finally:
            c.started = False
            if c in self._conns:
                self._conns.remove(c)
            sock.close()

    def _inputs(self, c: _Connection, payload: bytes) -> None:
        recipe = c.inputs.get(payload[0])
        if recipe is None:
            return
        names, st, counts = recipe
        try:
            vals = st.unpack(payload[1:1 + st.size])
        except struct.error:
            return
        with self.lock:
            i = 0
            for name, n in zip(names, counts):
                v = vals[i:i + n]
                i += n
                if name.startswith("input_int_register_"):
                    self.int_in[int(name.rsplit("_", 1)[1]) % 48] = v[0]
                elif name.startswith("input_double_register_"):
                    self.dbl_in[int(name.rsplit("_", 1)[1]) % 48] = v[0]
            if self.int_in[0] == SERVOJ:
                self.servo_commands += 1

    # ------------------------------------------------------------ dashboard, script
    def _dashboard(self, sock) -> None:
        try:
            sock.sendall(b"Connected: Universal Robots Dashboard Server\n")
            buf = b""
            while not self._stop.is_set():
                try:
                    chunk = sock.recv(4096)
                except TimeoutError:
                    continue
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    reply = self._dashboard_reply(line.decode("ascii", "replace").strip())
                    sock.sendall(reply.encode() + b"\n")
                    if reply == "Disconnected":
                        return
        except OSError:
            pass
        finally:
            sock.close()

    def _dashboard_reply(self, cmd: str) -> str:
        low = cmd.lower()
        if low == "polyscopeversion":
            return "URSoftware 5.11.1.108318 (Dec 06 2021)"
        if low == "get serial number":
            return "20215500001"
        if low == "get robot model":
            return self.model
        if low == "stop":
            with self.lock:
                self.program_running = False
                self.target = np.array(self.joints.q)
            return "Stopped"
        if low == "running":
            return f"Program running: {'true' if self.program_running else 'false'}"
        if low == "programstate":
            return ("PLAYING" if self.program_running else "STOPPED") + " <unnamed>"
        if low == "robotmode":
            return "Robotmode: RUNNING"
        if low == "safetystatus":
            return "Safetystatus: NORMAL"
        if low == "safetymode":
            return "Safetymode: NORMAL"
        if low == "is in remote control":
            return "true"
        if low == "quit":
            return "Disconnected"
        for word, reply in (("power on", "Powering on"), ("power off", "Powering off"), ("brake release", "Brake releasing"),
                            ("unlock protective stop", "Protective stop releasing"), ("close popup", "closing popup"),
                            ("popup", "showing popup"), ("close safety popup", "closing safety popup")):
            if low.startswith(word):
                return reply
        return f"could not understand: '{cmd}'"

    def _script(self, sock) -> None:
        """The script sink: whatever arrives is taken as the control script, which then runs."""
        try:
            while not self._stop.is_set():
                try:
                    chunk = sock.recv(65536)
                except TimeoutError:
                    continue
                if not chunk:
                    return
                with self.lock:
                    self.program_running = True
                    self.int_out[0] = 0
        except OSError:
            pass
        finally:
            sock.close()


def tcp_pose_function(arm):
    """q (rad) -> [x, y, z, rx, ry, rz] (m, rad): the arm's tool pose as UR reports it (a rotation vector)."""
    from dualarm.coordination.frames import log_so3_into
    from dualarm.robot._kin_kernels import fk_into, kin_table

    consts, jtype, _ = kin_table(arm, exact=True)
    T, rv = np.zeros((4, 4)), np.zeros(3)

    def pose(q):
        fk_into(consts, jtype, np.asarray(q, dtype=float), T)
        log_so3_into(np.ascontiguousarray(T[:3, :3]), rv)
        return [*T[:3, 3], *rv]

    return pose
