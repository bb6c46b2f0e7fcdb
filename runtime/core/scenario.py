"""Closed-loop scenarios (TOML): parsing, validation and packing into generated inputs.

A scenario file has the keys of ``runtime/core/scenarios/test-a.toml``; anything it leaves out takes
that file's value. Unknown keys, wrong shapes and negative variances are refused with one line
naming the key. The keys that fill the generated loop's packed ``ctrl`` input are declared by
the observers and laws of the registry (:mod:`symbolic.control.registry`); this module reads them
and derives nothing.
"""

from __future__ import annotations

import copy
import os
import sys
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.scenario_schema import (
    SCHEMA_CH6,
    ScenarioError,
    _check_value,
    control_schema,
    joint_matrix,
    merge,
    with_spec_defaults,
)
from itogen.symbolic.control.loop_specs import IDENTITY, CtrlKey, CtrlShape, Registry
from itogen.symbolic.control.registry import REGISTRY

SCENARIO_DIR = Path(__file__).parent / "scenarios"
BUILTIN = ("test-a", "test-b")
BUILTIN_CH6 = ("ch6", "ch6-thesis-noise", "ch6-long")


@dataclass
class Scenario:
    """A validated scenario: the parsed tree plus derived quantities."""

    data: dict
    source: str
    #: What a default scenario could not fit to the robot, or changed to fit it (also in
    #: its description).
    notes: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def n_samples(self) -> int:
        return int(round(self.data["duration"] / self.data["dt"]))

    def energy(self, n: int) -> float:
        """E: a number, or "matched" = the fixed law's ‖[Kp Kd]‖_F² = n(ω0⁴ + 4ζ0²ω0²)."""
        g = self.data["gain"]
        if g["E"] == "matched":
            return n * (g["omega0"] ** 4 + 4 * g["zeta0"] ** 2 * g["omega0"] ** 2)
        return float(g["E"])

    def reference(self, t: np.ndarray, table: str = "reference"):
        """x_d (2n × K) and q̈_d (n × K) at times t, analytic (``table="master"`` for the
        master trajectory of a Chapter 6 scenario)."""
        r = self.data[table]
        a, ph, c = (np.asarray(r[k], float)[:, None] for k in ("amplitude", "phase", "offset"))
        w = 2 * np.pi * r["frequency"]
        arg = w * t[None, :] + ph
        q = a * np.sin(arg) + c
        qdot = a * w * np.cos(arg)
        qddot = -a * w**2 * np.sin(arg)
        return np.vstack([q, qdot]), qddot

    def ctrl_value(self, key: CtrlKey, n: int) -> np.ndarray:
        """The packed values of one ``ctrl`` key (column-major), from the scenario or the
        key's default."""
        if key.scenario is None:
            value = key.default
        else:
            node = self.data
            for part in key.scenario.split("."):
                node = node[part]
            value = node
        if key.rule == "energy":
            value = self.energy(n)
        elif value == IDENTITY and key.shape is CtrlShape.STATE_MATRIX:
            value = np.eye(2 * n).ravel(order="F")
        elif key.shape is CtrlShape.JOINTS and key.broadcast:
            value = np.broadcast_to(np.asarray(value, float), (n,))
        elif key.shape is CtrlShape.JOINT_MATRIX:
            value = joint_matrix(value, n).ravel(order="F")
        return np.atleast_1d(np.asarray(value, float)).ravel(order="F")

    def ctrl_vector(self, layout, n: int, registry: Registry = REGISTRY) -> np.ndarray:
        """Pack the generated functions' ``ctrl`` input from the manifest's layout."""
        keys = {key.name: key for key in registry.ctrl_keys()}
        parts = []
        for name, size in layout:
            if name not in keys:
                raise ScenarioError(f"{self.source}: the generated loop takes a ctrl entry "
                                    f"{name!r} that no registered observer or law declares")
            v = self.ctrl_value(keys[name], n)
            if v.size != size:
                raise ScenarioError(f"{self.source}: {name} has {v.size} values, expected {size}")
            parts.append(v)
        return np.concatenate(parts)


def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"scenario file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from exc


def _model_defaults(model: str, kind: str, defaults: dict, source: str) -> dict:
    """``defaults`` (the Phantom's) for the Phantom, else the model's own default scenario's
    tree, for a scenario file to change."""
    from itogen.runtime.core.folders import resolve_folder
    from itogen.runtime.core.loader import LoadError, read_manifest

    try:
        folder = resolve_folder(model)
        manifest = read_manifest(folder)
    except LoadError as exc:
        raise ScenarioError(f"{source}: key 'model': {exc}") from exc
    if manifest["model"] == defaults["model"]:
        return defaults
    default = (default_scenario if kind == "control" else default_ch6_scenario)(
        manifest, str(folder))
    return {**copy.deepcopy(default.data), "name": defaults["name"],
            "description": defaults["description"]}


def _model_dof(model: str, source: str) -> int:
    from itogen.runtime.core.folders import resolve_folder
    from itogen.runtime.core.loader import LoadError, read_manifest

    try:
        return int(read_manifest(resolve_folder(model))["n"])
    except LoadError as exc:
        raise ScenarioError(f"{source}: key 'model': {exc}") from exc


#: A built-in scenario of the other kind, named where this kind is needed.
_OTHER_KIND = {
    "control": "{name!r} is a master–slave scenario (Chapter 6), for `itogen estimate` and "
               "`itogen simulate-slave`; a closed-loop scenario is {use} or a .toml file",
    "ch6": "{name!r} is a closed-loop scenario (Chapter 4), for `itogen simulate`, "
           "`c-example` and `sensitivity`; a master–slave scenario is {use} or a .toml file",
}


def load_scenario(name_or_path: str, *, kind: str = "control", model: str | None = None
                  ) -> Scenario:
    """A built-in scenario or a TOML file, validated for its model.

    ``kind="control"``: Chapter 4 (``test-a``, ``test-b``; defaults from test-a.toml);
    ``kind="ch6"``: master–slave (``ch6``, ``ch6-thesis-noise``, ``ch6-long``; defaults
    from ch6.toml). A scenario file for another model than the one those files were written
    for (the Phantom) gives only what it changes on top of that model's own default
    (:func:`default_scenario`, :func:`default_ch6_scenario`).
    """
    schema, builtin, base = ((control_schema(), BUILTIN, "test-a") if kind == "control"
                             else (SCHEMA_CH6, BUILTIN_CH6, "ch6"))
    defaults = _read_toml(SCENARIO_DIR / f"{base}.toml")
    if kind == "control":
        defaults.setdefault("observer", REGISTRY.default_observer)
        with_spec_defaults(defaults, REGISTRY)
    if name_or_path in builtin:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    else:
        path = Path(name_or_path)
        if path.suffix != ".toml" and not path.exists():
            other = BUILTIN_CH6 if kind == "control" else BUILTIN
            if name_or_path in other:
                raise ScenarioError(_OTHER_KIND[kind].format(name=name_or_path,
                                                            use=", ".join(builtin)))
            raise ScenarioError(f"unknown scenario {name_or_path!r}; use {', '.join(builtin)} "
                                "or a .toml file")
        if path.exists() and not path.is_file():
            what = "a folder" if path.is_dir() else "not a regular file"
            raise ScenarioError(f"{path}: not a scenario file ({what}); use "
                                f"{', '.join(builtin)} or a .toml file")
    given = _read_toml(path)
    contact = given.pop("contact", None) if kind == "control" else None
    if not given and contact is None and name_or_path not in builtin:
        raise ScenarioError(f"{path}: empty scenario file; give at least the keys that differ "
                            f"from {base}.toml (`itogen simulate --help` lists the built-ins)")
    if "name" not in given:  # a user's file is named after itself, not after the defaults
        defaults["name"], defaults["description"] = path.stem, f"scenario file {path.name}"
    model = model or given.get("model", defaults["model"])
    if not isinstance(model, str):
        raise ScenarioError(f"{path}: key 'model' must be a string")
    if model.endswith(".urdf"):      # a URDF named by the scenario: its generated folder
        from itogen.runtime.core.urdf import generated_for_urdf

        model = str(generated_for_urdf(path.parent / model if not Path(model).is_absolute()
                                       else model))
    if name_or_path not in builtin:
        defaults = _model_defaults(model, kind, defaults, str(path))
    given = {**given, "model": model}
    n = _model_dof(model, str(path))
    data = merge(schema, copy.deepcopy(defaults), given, n, str(path))
    if kind == "control" and data["duration"] < data["dt"]:
        raise ScenarioError(f"{path}: key 'duration' must be at least one sample (dt)")
    if contact is not None:
        data["contact"] = _contact_table(contact, str(path))
    return Scenario(data=data, source=str(path))


def scenario_and_model(scenario: str | None, urdf: str | None, *,
                       lock: Mapping[str, float | None] | None = None,
                       fix_inertia: bool = False, groups=None, sensitivity: bool = False):
    """The control scenario and model folder of ``--scenario``/``--urdf``: a scenario file for
    the URDF's model, the URDF's default scenario, or a scenario with its own model
    (``lock``, ``fix_inertia``: how the URDF's model is made). ``groups(manifest)``: the
    function groups the command will call, compiled in the background from the moment the
    URDF's code is generated (with ``dynamics``, which its default scenario calls).
    ``sensitivity``: the URDF's folder with the Chapter 5 group."""
    from itogen.runtime.core.loader import prefetch, read_manifest
    from itogen.runtime.core.urdf import generated_for_urdf

    if urdf is None:
        if scenario == "contact":
            raise ItogenError.naming("{scenario} contact needs {urdf} PATH: the link that "
                                     "touches the surface, and its kinematics, are the URDF's")
        if scenario is None:
            raise ItogenError.naming("give {scenario} (test-a, test-b or a .toml file) or "
                                     "{urdf} PATH")
        return load_scenario(scenario), None
    folder = generated_for_urdf(urdf, lock=lock, fix_inertia=fix_inertia,
                                sensitivity=sensitivity)
    if groups is not None:
        prefetch(folder, ("dynamics", *groups(read_manifest(folder))), eager=False)
    if scenario == "contact":
        return contact_scenario(read_manifest(folder), str(folder)), str(folder)
    if scenario is not None:
        return load_scenario(scenario, model=str(folder)), str(folder)
    default = default_scenario(read_manifest(folder), str(folder))
    for note in default.notes:
        print(f"itogen: note: default scenario: {note}", file=sys.stderr)
    return default, str(folder)


#: The keys of a scenario's [contact] table (the contact scenario; defaults: contact.toml).
CONTACT_SCHEMA = {"axis": ("str", ("auto", "x", "y", "z", "-x", "-y", "-z")),
                  "press": ("float", "nonnegative"), "stiffness": ("float", "positive"),
                  "damping": ("float", "nonnegative"), "friction": ("float", "nonnegative"),
                  "v_eps": ("float", "positive")}


def _contact_table(given, source: str) -> dict:
    """A [contact] table validated, with contact.toml's values for what it leaves out."""
    if not isinstance(given, dict):
        raise ScenarioError(f"{source}: 'contact' must be a table [contact]")
    defaults = _read_toml(SCENARIO_DIR / "contact.toml")["contact"]
    table = merge(CONTACT_SCHEMA, defaults, given, 0, source, "contact.")
    if table["press"] >= 1:
        raise ScenarioError(f"{source}: key 'contact.press' must be below 1 (a share of the "
                            f"link's range), got {table['press']!r}")
    return table


def contact_scenario(manifest: dict, folder: str) -> Scenario:
    """The built-in contact scenario of a model: its default scenario, as long as
    contact.toml says, with contact.toml's [contact] table."""
    base = _read_toml(SCENARIO_DIR / "contact.toml")
    scenario = default_scenario(manifest, folder, duration=base["duration"])
    n = int(manifest["n"])
    scenario.data.update(name=base["name"], contact=_contact_table({}, "contact.toml"),
                         **{key: _check_value(key, *control_schema()[key], base[key], n,
                                              "contact.toml")
                            for key in ("sigma_w", "sigma_a", "r_var")})
    scenario.data["description"] += "; a link touching a compliant plane"
    return scenario


#: The default scenario of a model with no scenario of its own (:func:`default_scenario`):
#: the largest reference amplitude [rad], and τ_max [N·m] where a URDF gives no effort limit.
DEFAULT_AMPLITUDE = 0.3        # [rad]
DEFAULT_TAU_MAX = 1e3          # [N·m]


def _effort_bounds(manifest: dict) -> list[float]:
    """τ_max per joint: the URDF's effort limits where it gives them, else DEFAULT_TAU_MAX."""
    efforts = manifest.get("effort_limits") or [None] * int(manifest["n"])
    return [float(e) if e else DEFAULT_TAU_MAX for e in efforts]


#: The default master–slave scenario of a model with none of its own: PD gains of the
#: error dynamics ω = 10 rad/s, ζ = 0.7 (acceleration units, as ch6.toml's), σ_E and the
#: record length of ch6.toml, the master on the default control reference.
DEFAULT_CH6_OMEGA, DEFAULT_CH6_ZETA = 10.0, 0.7


def default_ch6_scenario(manifest: dict, folder: str) -> Scenario:
    """A master–slave (Chapter 6) scenario for any generated model."""
    n = int(manifest["n"])
    data = copy.deepcopy(_read_toml(SCENARIO_DIR / "ch6.toml"))
    control = default_scenario(manifest, folder)
    w, z = DEFAULT_CH6_OMEGA, DEFAULT_CH6_ZETA
    data.update(name="default-ch6", model=str(folder),
                description=f"default master–slave scenario for {manifest['model']} (n = {n})")
    data["gains"] = {"Kp": (w ** 2 * np.eye(n)).tolist(), "Kd": (2 * z * w * np.eye(n)).tolist()}
    data["master"] = {k: control.data["reference"][k]
                      for k in ("amplitude", "frequency", "phase", "offset")}
    return Scenario(data=merge(SCHEMA_CH6, data, {}, n, data["description"]), source="default")


def default_scenario(manifest: dict, folder: str, *, duration: float | None = None,
                     cache_dir: str | os.PathLike | None = None) -> Scenario:
    """A control scenario fitted to any generated model (``manifest`` and its ``folder``).

    Test A's settings where they are not the Phantom's, and what the robot gives for the rest
    (:mod:`runtime.core.robot_defaults`): the reference at the middle of each joint's range,
    0.5 Hz, amplitude ≤ 0.3 rad (or ¼ of the half-range), joints ¼ period apart, halved where
    its torque would exceed half the effort limit (and where even a small amplitude does not
    fit, the centre moved to where holding still takes less of the bounds); τ_max from the
    effort limits; process noise an acceleration noise σ_a dB on every joint (no torque noise:
    it would drive a light joint of a coupled arm by what its heavy neighbours' torque noise
    couples in); ω0 at most a tenth of the Nyquist frequency; the workbook PD as the same ω0,
    ζ0 in torque units (× 1/(M⁻¹)_ii). What did not fit, or was moved to fit, is in the
    description and in :attr:`Scenario.notes`. ``cache_dir``: where the model's dynamics
    group is compiled for that fit (as :func:`~runtime.core.loader.load` takes it).
    """
    from itogen.runtime.core import robot_defaults as fit
    from itogen.runtime.core.loader import load

    n = int(manifest["n"])
    data = with_spec_defaults(copy.deepcopy(_read_toml(SCENARIO_DIR / "test-a.toml")), REGISTRY)
    data.setdefault("observer", REGISTRY.default_observer)
    lo, hi = (np.clip(np.asarray(manifest[k], float), -np.pi, np.pi)
              for k in ("q_lower", "q_upper"))
    data.update(name="default", model=str(folder),
                description=f"default scenario for {manifest['model']} (n = {n})",
                tau_max=_effort_bounds(manifest))
    if duration is not None:
        data["duration"] = float(duration)
    centre = (lo + hi) / 2
    data["reference"].update(
        amplitude=np.minimum(DEFAULT_AMPLITUDE, (hi - lo) / 8).tolist(),
        phase=(np.arange(n) * np.pi / 2).tolist(), offset=centre.tolist())
    gen = load(folder, groups=("dynamics",), cache_dir=cache_dir)  # the fit calls M and N
    amplitude = data["reference"]["amplitude"]
    data["reference"]["amplitude"], notes = fit.fit_amplitudes(gen, data["reference"],
                                                               data["tau_max"])
    if notes:                      # the middle of the range asks too much: move the centre
        moved = fit.fit_centre(gen, centre, amplitude, lo, hi, data["tau_max"])
        ref = dict(data["reference"], amplitude=amplitude, offset=moved.tolist())
        fitted, moved_notes = fit.fit_amplitudes(gen, ref, data["tau_max"])
        if len(moved_notes) < len(notes):
            data["reference"].update(amplitude=fitted, offset=moved.tolist())
            notes = [f"centre moved from the middle of the joint range (gravity there: "
                     f"{fit.gravity_share(gen, centre, data['tau_max']).max():.0%} of a "
                     f"bound; here {fit.gravity_share(gen, moved, data['tau_max']).max():.0%})",
                     *moved_notes]
            centre = moved
    data["sigma_w"], data["sigma_a"] = 0.0, fit.SIGMA_A
    g = data["gain"]
    g["omega0"] = fit.feedback_frequency(g["omega0"], data["dt"])
    inertia = fit.apparent_inertia(gen, centre)
    data["workbook"].update(kp=(g["omega0"] ** 2 * inertia).tolist(),
                            kd=(2 * g["zeta0"] * g["omega0"] * inertia).tolist())
    if notes:
        data["description"] += "; " + "; ".join(notes)
    return Scenario(data=merge(control_schema(), data, {}, n, data["description"]),
                    source="default", notes=tuple(notes))
