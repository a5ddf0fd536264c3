"""Universal Robots' RTDE wire format, from its public description (protocol version 2).

A package is ``uint16 size`` (header included) + ``uint8 type`` + payload,
big-endian.  Types: ``V`` request protocol version, ``v`` controller
version, ``O``/``I`` output/input recipe set-up (a frequency, for outputs,
then comma-separated variable names; answered by a recipe id and the
variables' types), ``S``/``P`` start/pause, ``U`` a data package (recipe id,
then the values), ``M`` a text message.  Only what the emulator
(:mod:`dualarm.realtime.emulator`) speaks.
"""

from __future__ import annotations

import re
import socket
import struct

V, V_CTRL, OUT_SETUP, IN_SETUP, START, PAUSE, DATA, TEXT = (ord(c) for c in "VvOISPUM")

#: struct codes of the RTDE types
TYPE_CODES = {"BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i", "DOUBLE": "d",
              "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I"}

#: values per variable of each type
TYPE_SIZES = {t: int(c[0]) if c[0].isdigit() else 1 for t, c in TYPE_CODES.items()}

_V6 = "VECTOR6D"
#: output variables the emulator knows, by name (the controller's public list, the parts a client of ours may ask for)
OUTPUTS = {
    "timestamp": "DOUBLE", "target_q": _V6, "target_qd": _V6, "target_qdd": _V6, "target_current": _V6, "target_moment": _V6,
    "actual_q": _V6, "actual_qd": _V6, "actual_current": _V6, "joint_control_output": _V6, "actual_TCP_pose": _V6,
    "actual_TCP_speed": _V6, "actual_TCP_force": _V6, "target_TCP_pose": _V6, "target_TCP_speed": _V6,
    "actual_digital_input_bits": "UINT64", "joint_temperatures": _V6, "actual_execution_time": "DOUBLE",
    "robot_mode": "INT32", "joint_mode": "VECTOR6INT32", "safety_mode": "INT32", "safety_status": "INT32",
    "actual_tool_accelerometer": "VECTOR3D", "speed_scaling": "DOUBLE", "target_speed_fraction": "DOUBLE",
    "actual_momentum": "DOUBLE", "actual_main_voltage": "DOUBLE", "actual_robot_voltage": "DOUBLE",
    "actual_robot_current": "DOUBLE", "actual_joint_voltage": _V6, "actual_digital_output_bits": "UINT64",
    "runtime_state": "UINT32", "elbow_position": "VECTOR3D", "elbow_velocity": "VECTOR3D",
    "robot_status_bits": "UINT32", "safety_status_bits": "UINT32", "analog_io_types": "UINT32",
    "standard_analog_input0": "DOUBLE", "standard_analog_input1": "DOUBLE", "standard_analog_output0": "DOUBLE",
    "standard_analog_output1": "DOUBLE", "io_current": "DOUBLE", "tool_mode": "UINT32", "tool_analog_input_types": "UINT32",
    "tool_analog_input0": "DOUBLE", "tool_analog_input1": "DOUBLE", "tool_output_voltage": "INT32",
    "tool_output_current": "DOUBLE", "tool_temperature": "DOUBLE", "tcp_force_scalar": "DOUBLE",
    "output_bit_registers0_to_31": "UINT32", "output_bit_registers32_to_63": "UINT32", "payload": "DOUBLE",
    "payload_cog": "VECTOR3D", "payload_inertia": _V6, "script_control_line": "UINT32", "ft_raw_wrench": _V6,
    "joint_position_deviation_ratio": "DOUBLE", "collision_detection_ratio": "DOUBLE",
}
_IN_FIXED = {
    "standard_digital_output_mask": "UINT8", "standard_digital_output": "UINT8", "configurable_digital_output_mask": "UINT8",
    "configurable_digital_output": "UINT8", "tool_digital_output_mask": "UINT8", "tool_digital_output": "UINT8",
    "standard_analog_output_mask": "UINT8", "standard_analog_output_type": "UINT8", "standard_analog_output_0": "DOUBLE",
    "standard_analog_output_1": "DOUBLE", "speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE",
    "external_force_torque": _V6, "input_bit_registers0_to_31": "UINT32", "input_bit_registers32_to_63": "UINT32",
}
_REG = re.compile(r"^(input|output)_(int|double|bit)_register_(\d+)$")


def variable_type(name: str, direction: str) -> str:
    """The RTDE type of variable ``name`` (``direction`` "input" or "output"), or "NOT_FOUND"."""
    m = _REG.match(name)
    if m and m.group(1) == direction and int(m.group(3)) < 128:
        return {"int": "INT32", "double": "DOUBLE", "bit": "BOOL"}[m.group(2)]
    table = OUTPUTS if direction == "output" else _IN_FIXED
    return table.get(name, "NOT_FOUND")


def recipe_struct(types: list[str]) -> struct.Struct:
    """The big-endian struct of a recipe's values (after the recipe id)."""
    return struct.Struct(">" + "".join(TYPE_CODES[t] for t in types))


def names_of(payload: bytes) -> list[str]:
    """A set-up's comma-separated names; the empty name a trailing comma leaves is dropped."""
    return [n for n in payload.decode("ascii", "replace").split(",") if n]


def package(kind: int, payload: bytes = b"") -> bytes:
    """One package: size, type, payload."""
    return struct.pack(">HB", 3 + len(payload), kind) + payload


def read_exact(sock: socket.socket, n: int) -> bytes:
    """n bytes from ``sock`` (its own timeout applies); raises ConnectionError at end of stream."""
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("connection closed")
        buf += chunk
    return bytes(buf)


def read_package(sock: socket.socket) -> tuple[int, bytes]:
    """(type, payload) of the next package."""
    size, kind = struct.unpack(">HB", read_exact(sock, 3))
    if size < 3:
        raise ConnectionError(f"bad RTDE package size {size}")
    return kind, read_exact(sock, size - 3)
