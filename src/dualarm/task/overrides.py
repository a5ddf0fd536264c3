"""Vary a validated scenario by dotted keys, through the same validation as a scenario file.

``apply_overrides(scenario, {"sensor.latency_ms": 20, "dmc.R": 5.0})`` sets
each dotted key in the scenario's plain form and validates the whole again
(:func:`dualarm.task.scenario.scenario_from_dict`), so a key the schema does
not know, a value it refuses or a combination it forbids is a
:class:`~dualarm.errors.ConfigError` naming the dotted key, exactly as in a
file.  ``Scenario.with_overrides`` calls it.

A key may name a whole table (``"frames.master_base_to_slave_base"`` with a
``{xyz_m, rpy_deg}`` dict) or a leaf inside one; a table that is unset in the
scenario (``None``, such as an automatically placed slave's transform) is
created when a leaf inside it is set.
"""

from __future__ import annotations

import copy
import math

from dualarm.errors import ConfigError


def _err(message: str, field: str) -> ConfigError:
    return ConfigError(message, field, prefix=False)


def _check_key(key) -> list[str]:
    if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
        raise _err(f"override key {key!r}: must be a dotted scenario key such as 'sensor.latency_ms'", str(key))
    return key.split(".")


def _check_value(key: str, value) -> None:
    """Non-finite numbers are refused here too (TOML and Python both can make them)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise _err(f"{key}: must be a finite number, got {value!r}", key)
    if isinstance(value, (list, tuple)):
        for v in value:
            _check_value(key, v)
    if isinstance(value, dict):
        for k, v in value.items():
            _check_value(f"{key}.{k}", v)


def set_dotted(data: dict, key: str, value) -> None:
    """Set ``key`` (dotted) in the nested dict ``data`` in place; a missing or ``None`` table is created."""
    parts = _check_key(key)
    node = data
    for i, p in enumerate(parts[:-1]):
        nxt = node.get(p)
        if nxt is None:
            nxt = node[p] = {}
        if not isinstance(nxt, dict):
            where = ".".join(parts[: i + 1])
            raise _err(f"{key}: {where} is a value ({nxt!r}), not a table", key)
        node = nxt
    node[parts[-1]] = copy.deepcopy(list(value) if isinstance(value, tuple) else value)


def get_dotted(data: dict, key: str):
    """The value at ``key`` (dotted) in a nested dict (None inside an unset table); KeyError naming the key if absent."""
    node = data
    for p in _check_key(key):
        if node is None:  # inside a table the scenario leaves unset
            return None
        if not isinstance(node, dict) or p not in node:
            raise KeyError(key)
        node = node[p]
    return node


def apply_overrides(scenario, overrides: dict, source: str = "overrides"):
    """A new :class:`~dualarm.task.scenario.Scenario`: ``scenario`` with each dotted key set, validated whole.

    ``source`` names the origin in error messages (``"overrides: sensor.latency_ms: ..."``).
    """
    from dualarm.task.scenario import scenario_from_dict

    if not isinstance(overrides, dict):
        raise _err(f"{source}: overrides must be a dict of dotted keys, got {type(overrides).__name__}", "overrides")
    data = scenario.model_dump()
    for key, value in overrides.items():
        try:
            _check_key(key)
            _check_value(key, value)
            set_dotted(data, key, value)
        except ConfigError as exc:
            raise _err(f"{source}: {exc}", exc.field) from None
    return scenario_from_dict(data, source)


__all__ = ["apply_overrides", "get_dotted", "set_dotted"]
