"""The schema of a scenario file and its validation: keys, kinds, rules, one line per error.

The keys that fill a generated loop's packed ``ctrl`` come from the registry of observers and
laws (:mod:`symbolic.control.registry`: each spec's :class:`~symbolic.control.loop_specs.CtrlKey`);
the others are the scenario's own (reference, initial covariance, the master–slave tables).
"""

from __future__ import annotations

import math

import numpy as np

from itogen.runtime.core.errors import ItogenError
from itogen.symbolic.control.loop_specs import CtrlKey, CtrlShape, Registry
from itogen.symbolic.control.registry import REGISTRY


class ScenarioError(ItogenError):
    """A scenario file is unreadable or has a bad key."""


def control_schema(registry: Registry = REGISTRY) -> dict:
    """key → (kind, rule) of a control scenario; kind "n" is a list of n floats, "float",
    "str". The keys that fill the generated loop's ``ctrl`` come from the registry (each
    observer's and law's :class:`~symbolic.control.loop_specs.CtrlKey`), the rest are the scenario's
    own."""
    top, tables = {}, {}
    for key in registry.ctrl_keys():
        if key.scenario is None:
            continue
        table, _, name = key.scenario.rpartition(".")
        (tables.setdefault(table, {}) if table else top)[name] = _rule(key)
    return {
        "name": ("str", None), "description": ("str", None), "model": ("str", None),
        "observer": ("str", registry.observer_names()),
        "duration": ("float", "positive"), **top,
        "reference": {"amplitude": ("n", None), "frequency": ("float", "nonnegative"),
                      "phase": ("n", None), "offset": ("n", None)},
        **tables,
        "initial": {"p_position": ("float", "nonnegative"),
                    "p_velocity": ("float", "nonnegative")},
    }


def _rule(key: CtrlKey) -> tuple:
    """The scenario schema's (kind, rule) of a ``ctrl`` key."""
    if key.rule == "energy":
        return ("E", None)
    if key.shape is CtrlShape.JOINT_MATRIX:
        return ("float_n_or_nxn", key.rule)
    if key.shape is CtrlShape.JOINTS:
        return ("float_or_n", key.rule) if key.broadcast else ("n", key.rule)
    return ("float", key.rule)


def with_spec_defaults(defaults: dict, registry: Registry) -> dict:
    """``defaults`` (a scenario's tree) with each registered key's own default where the tree
    has none (a key of an observer or law that test-a.toml does not know)."""
    for key in registry.ctrl_keys():
        if key.scenario is None or key.default is None:
            continue
        *tables, name = key.scenario.split(".")
        node = defaults
        for table in tables:
            node = node.setdefault(table, {})
        node.setdefault(name, key.default)
    return defaults


#: The master–slave scenarios of Chapter 6 (defaults: ``ch6.toml``).
SCHEMA_CH6 = {
    "name": ("str", None), "description": ("str", None), "model": ("str", None),
    "samples": ("int", "positive"), "dt": ("float", "positive"),
    "sigma_e": ("float", "positive"),
    "gains": {"Kp": ("nxn", None), "Kd": ("nxn", None)},
    "master": {"amplitude": ("n", None), "frequency": ("float", "nonnegative"),
               "phase": ("n", None), "offset": ("n", None)},
}


def joint_matrix(value, n: int) -> np.ndarray:
    """An n × n matrix from a scenario value: one number (× I), a diagonal, or the matrix."""
    value = np.asarray(value, float)
    if value.ndim == 0:
        return float(value) * np.eye(n)
    return np.diag(value) if value.ndim == 1 else value


def _check_value(key, kind, rule, value, n, source):
    where = f"{source}: key {key!r}"
    if kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(f"{where} must be a string")
        if rule and value not in rule:
            raise ScenarioError(f"{where} must be one of {', '.join(rule)}, got {value!r}")
        return value
    if kind == "E":
        if value == "matched":
            return value
        kind, rule = "float", "positive"
    if kind == "float_n_or_nxn":    # a matrix: one number (× I), its diagonal, or all of it
        if isinstance(value, list) and value and isinstance(value[0], list):
            return _check_value(key, "nxn", None, value, n, source)
        kind = "float_or_n"
    if kind == "float_or_n":     # one bound for every joint, or one per joint
        if isinstance(value, list):
            values = _check_value(key, "n", None, value, n, source)
            if rule == "positive" and min(values) <= 0:
                raise ScenarioError(f"{where} must be > 0 for every joint, got {value!r}")
            if rule == "nonnegative" and min(values) < 0:
                raise ScenarioError(f"{where} must be ≥ 0 for every joint, got {value!r}")
            return values
        kind = "float"
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise ScenarioError(f"{where} must be a positive integer, got {value!r}")
        return value
    if kind == "nxn":
        if (not isinstance(value, list) or len(value) != n
                or not all(isinstance(row, list) and len(row) == n
                           and all(isinstance(v, int | float) and not isinstance(v, bool)
                                   and math.isfinite(v) for v in row) for row in value)):
            raise ScenarioError(f"{where} must be a {n} × {n} list of lists of numbers")
        return [[float(v) for v in row] for row in value]
    if kind == "n":
        if (not isinstance(value, list) or len(value) != n
                or not all(isinstance(v, int | float) for v in value)):
            raise ScenarioError(f"{where} must be a list of {n} numbers, got {value!r}")
        value = [float(v) for v in value]
        bad = [v for v in value if not math.isfinite(v)]
    else:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"{where} must be a number, got {value!r}")
        value = float(value)
        bad = [value] if not math.isfinite(value) else []
        if rule == "positive" and value <= 0:
            raise ScenarioError(f"{where} must be > 0, got {value!r}")
        if rule == "nonnegative" and value < 0:
            raise ScenarioError(f"{where} must be ≥ 0 (a variance or intensity), got {value!r}")
    if bad:
        raise ScenarioError(f"{where} must be finite")
    return value


def merge(schema, defaults, given, n, source, prefix=""):
    if prefix:   # a table's keys in the order its defaults write them (test-a.toml), then
        schema = {**{k: schema[k] for k in defaults if k in schema}, **schema}   # the rest
    out = {}
    for key in given:
        if key not in schema:
            raise ScenarioError(f"{source}: unknown key {prefix + key!r} "
                                f"(known: {', '.join(prefix + k for k in schema)})")
    for key, rule in schema.items():
        value = given.get(key, defaults.get(key))
        if isinstance(rule, dict):
            if not isinstance(value, dict):
                raise ScenarioError(f"{source}: {prefix + key!r} must be a table [{key}]")
            out[key] = merge(rule, defaults.get(key, {}), value, n, source, f"{key}.")
        else:
            out[key] = _check_value(prefix + key, *rule, value, n, source)
    return out
