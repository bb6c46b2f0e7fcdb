"""Closed-loop Monte Carlo through the generated ``closed_loop_sim_<law>`` (thesis §4.7, Table 4.4).

A run is a few calls of the generated ``mapaccum`` (one per chunk of samples), never a Python
call per sample. Noise is drawn by ``numpy.random.default_rng(seed)`` so a seed reproduces a
run exactly; seed k of a campaign is ``base_seed + k``, and a seed's result depends on nothing
else, so the seeds may run on any workers (:mod:`runtime.core.campaign`). A run that diverges
(:func:`first_divergence`) ends with the chunk in which it did; its metrics cover the samples
before the divergence, and the summary lists where and why each such seed diverged.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, fields, replace
from functools import partial

import numpy as np

from itogen.runtime.core.campaign import model_reference, run_campaign, worker_model
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.folders import resolve_folder
from itogen.runtime.core.loader import GeneratedModel, load, read_manifest
from itogen.runtime.core.scenario import Scenario
from itogen.symbolic.control.registry import REGISTRY

#: The laws a loop may run, as the registry holds them.
LAWS = REGISTRY.law_names()
#: |q| beyond this [rad] counts as diverged.
DIVERGED_Q = 10.0
#: Why a run diverged, in the order :func:`first_divergence` looks for them at a sample.
CAUSES = ("plant state", "estimate", "torque", "covariance or observer state",
          f"|q| > {DIVERGED_Q:g} rad")
#: The transient the thesis's zoomed panels (a) show, Figs. 4.6–4.13 [s]; the rest is "steady".
TRANSIENT_S = 0.5
#: Summary keys that hold one value per joint (mean and std over seeds).
PER_JOINT = ("rms_position", "rms_position_after_1s", "rms_position_transient",
             "rms_position_steady", "rms_velocity", "rms_velocity_transient",
             "rms_velocity_steady", "rms_observer_position", "rms_observer_velocity",
             "chatter_torque")


@dataclass
class Run:
    """One seed's time series: t (K), x, x_d, x_hat (2n × K), z, qddot_d, tau (n × K),
    Kp, Kd (n² × K, column-major), status (K).

    ``diverged_sample`` is the first sample at which the loop diverged, ``diverged_cause`` its
    index in ``CAUSES`` (−1, −1: it did not); the series of a run that diverged end with the
    chunk of that sample.
    """

    t: np.ndarray
    x: np.ndarray
    x_d: np.ndarray
    x_hat: np.ndarray
    tau: np.ndarray
    Kp: np.ndarray
    Kd: np.ndarray
    status: np.ndarray
    z: np.ndarray
    qddot_d: np.ndarray
    diverged_sample: int = -1
    diverged_cause: int = -1

    @property
    def divergence(self) -> dict | None:
        """``{"sample", "t", "cause"}`` of the divergence that ended the run, or None."""
        k = self.diverged_sample
        if k < 0:
            return None
        return {"sample": k, "t": float(self.t[k]), "cause": CAUSES[self.diverged_cause]}

    def before_divergence(self) -> Run:
        """The samples before the divergence (all of them when the run did not diverge)."""
        if self.diverged_sample < 0:
            return self
        series = (f.name for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray))
        return replace(self, **{name: getattr(self, name)[..., :self.diverged_sample]
                                for name in series})


def divergence_text(sample: int, t: float, cause: str) -> str:
    """``diverged at t = 1.234 s (sample 1234): estimate not finite``."""
    what = cause if cause == CAUSES[-1] else f"{cause} not finite"
    return f"diverged at t = {t:.6g} s (sample {sample}): {what}"


def first_divergence(x, x_hat, tau, status, observer_next, *, nonfinite_bit: int,
                     q_limit: float | None = DIVERGED_Q) -> tuple[int, int] | None:
    """The first sample at which a loop diverged and why (an index into ``CAUSES``), or None.

    Parameters
    ----------
    x, x_hat : (2n, K) array
        Plant state at t_k and the estimate at t_k.
    tau : (n, K) array
        Applied torque [N·m].
    status : (K,) array
        Status words; ``nonfinite_bit`` marks a non-finite observer state, covariance or raw
        torque (the torque is then sent as zero).
    observer_next : (m, K) array
        The observer state and covariance each sample hands on: finite with the bit set means
        the raw torque was not finite.
    q_limit : float, optional
        |q| beyond this [rad] counts too; None: only non-finite values do.
    """
    def not_finite(a):
        return ~np.all(np.isfinite(a), axis=0)

    flagged = (np.asarray(status).astype(np.int64) & nonfinite_bit) > 0
    with np.errstate(invalid="ignore"):
        far = (np.any(np.abs(x[:np.shape(tau)[0]]) > q_limit, axis=0) if q_limit is not None
               else np.zeros_like(flagged))
    bad = np.vstack([not_finite(x), not_finite(x_hat),
                     not_finite(tau) | (flagged & ~not_finite(observer_next)), flagged, far])
    hit = np.flatnonzero(bad.any(axis=0))
    if not hit.size:
        return None
    return int(hit[0]), int(np.argmax(bad[:, hit[0]]))


def _rows(a: np.ndarray, layout) -> dict:
    """The named row blocks of ``a`` (a manifest layout: names and sizes, in order)."""
    out, k = {}, 0
    for name, size in layout:
        out[name] = a[k:k + size]
        k += size
    return out


def chunk_divergence(layouts: dict, y: np.ndarray, s: np.ndarray, samples: int, *,
                     q_limit: float | None = DIVERGED_Q) -> tuple[int, int] | None:
    """:func:`first_divergence` over the first ``samples`` columns of one ``closed_loop_sim``
    call's outputs ``y`` and ``s`` (``layouts``: the manifest's)."""
    out = _rows(y[:, :samples], layouts["loop_output"])
    state = _rows(s[:, :samples], layouts["loop_state"])
    return first_divergence(out["x"], out["x_post"], out["tau"], out["status"][0],
                            np.vstack([state["x_hat"], state["P"]]), q_limit=q_limit,
                            nonfinite_bit=layouts["status_bits"]["nonfinite"])


def loop_suffix(gen: GeneratedModel, law: str, observer: str | None) -> str:
    """``lyapunov_kb`` …: the name of the generated loop that runs ``law`` with ``observer``
    (a law that fixes its own observer, as the workbook does, ignores it), after
    ``closed_loop_sim_``."""
    suffix = _suffix(law, observer)
    if not suffix or f"closed_loop_sim_{suffix}" not in gen.manifest["functions"]:
        loops = ", ".join(f"{a} with {b}" for a, b, _ in gen.manifest["layouts"]["loops"])
        raise ItogenError(f"no generated loop for law {law!r} with observer {observer!r} in "
                          f"model {gen.name!r}; it has {loops} (an observer generated on "
                          "request, as kalman-bucy for the Phantom, runs with the laws its "
                          "spec names)")
    return suffix


def _suffix(law: str, observer: str | None) -> str | None:
    law_spec = REGISTRY.law(law)
    obs = REGISTRY.observers.get(law_spec.observer or observer or REGISTRY.default_observer)
    return (obs and REGISTRY.pairs(law_spec, obs) and REGISTRY.loop_suffix(law_spec, obs)
            ) or None


def loop_groups(manifest: dict, law: str, observer: str | None) -> tuple[str, ...]:
    """The function groups a run of ``law`` with ``observer`` compiles: its loop's (the
    initial filter state is computed in the VM), of a robot's many."""
    name = f"closed_loop_sim_{_suffix(law, observer)}"
    return (manifest["functions"][name]["group"],) if name in manifest["functions"] else ()


def initial_state(gen: GeneratedModel, scenario: Scenario, x_d0: np.ndarray) -> np.ndarray:
    """Loop state at t = 0: x = x̂ = x_d(0), P(0), filter at rest, zero torque and gain."""
    n, lay, ini = gen.n, gen.manifest["layouts"], scenario.data["initial"]
    P0 = np.diag([ini["p_position"]] * n + [ini["p_velocity"]] * n)
    wb = scenario.data["workbook"]
    # Called once a run: in CasADi's VM, so that a run compiles its loop's group only (the
    # observer group is a robot's 1 MB of EKF C, 12 s to compile for this one call).
    init = gen.serialized("lowpass_init")
    aux0 = np.array(init(q0=x_d0[:n], dt=scenario.data["dt"], omega_c=wb["omega_c"],
                         zeta_c=wb["zeta_c"])["aux"]).ravel()
    parts = {"x": x_d0, "x_hat": x_d0, "P": P0.ravel(order="F"), "aux": aux0,
             "tau_prev": np.zeros(n), "K_prev": np.zeros(2 * n * n)}
    return np.concatenate([parts[name] for name, _ in lay["loop_state"]])


def _inputs(gen: GeneratedModel, scenario: Scenario, seed: int):
    """Times, reference and standard-normal noise over whole chunks (the last one padded)."""
    n, lay = gen.n, gen.manifest["layouts"]
    chunk = lay["chunk"]
    t = np.arange(-(-scenario.n_samples // chunk) * chunk) * scenario.data["dt"]
    x_d, qddot_d = scenario.reference(t)
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((n, t.size))
    w = rng.standard_normal((n * lay["n_sub"], t.size))
    return t, x_d, qddot_d, v, w


def run_seed(gen: GeneratedModel, scenario: Scenario, law: str, seed: int, *,
             observer: str | None = None, theta=None, theta_plant=None) -> Run:
    """Simulate one seed over the scenario's horizon, or up to the end of the chunk in which
    it diverged (:func:`first_divergence`); ``theta`` is the controller's model,
    ``theta_plant`` the simulated robot's (default: the same)."""
    lay = gen.manifest["layouts"]
    suffix = loop_suffix(gen, law, observer or scenario.data["observer"])
    sim = gen.fast(f"closed_loop_sim_{suffix}")
    chunk, K = lay["chunk"], scenario.n_samples
    t, x_d, qddot_d, v, w = _inputs(gen, scenario, seed)
    ctrl = scenario.ctrl_vector(lay["ctrl"], gen.n)
    theta = gen.theta_nominal if theta is None else np.asarray(theta, float)
    theta_plant = theta if theta_plant is None else np.asarray(theta_plant, float)
    s = initial_state(gen, scenario, x_d[:, 0])
    ys, found = [], None
    for start in range(0, K, chunk):
        cols = slice(start, start + chunk)
        out = sim(s0=s, x_d=x_d[:, cols], qddot_d=qddot_d[:, cols], v=v[:, cols],
                  w=w[:, cols], ctrl=ctrl, theta_plant=theta_plant, theta=theta)
        ys.append(out["y"])
        found = chunk_divergence(lay, out["y"], out["s"], min(chunk, K - start))
        if found is not None:
            found = (start + found[0], found[1])
            break
        s = out["s"][:, -1]
    y = _rows(np.hstack(ys)[:, :K], lay["loop_output"])
    k = y["x"].shape[1]
    # The measurements the loop saw, as the generated code forms them (z = q + σ_v v).
    z = y["x"][:gen.n] + np.sqrt(scenario.data["r_var"]) * v[:, :k]
    sample, cause = found or (-1, -1)
    return Run(t=t[:k], x=y["x"], x_d=x_d[:, :k], x_hat=y["x_post"], tau=y["tau"], Kp=y["Kp"],
               Kd=y["Kd"], status=y["status"][0], z=z, qddot_d=qddot_d[:, :k],
               diverged_sample=sample, diverged_cause=cause)


def _rms(a, mask=None):
    a = a if mask is None else a[:, mask]
    if a.shape[1] == 0:   # e.g. "after 1 s" of a shorter run
        return np.full(a.shape[0], np.nan)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.sqrt(np.mean(a**2, axis=1))


def chatter(series: np.ndarray) -> np.ndarray:
    """RMS over time of the sample-to-sample change of each row of ``series`` (rows × K)."""
    return _rms(np.diff(series, axis=1))


def metrics(run: Run, n: int, saturated_bit: int) -> dict:
    """Per-joint metrics of one run, the transient (t < ``TRANSIENT_S``) apart from
    the steady part, and the chatter: RMS sample-to-sample change of the torque per joint and
    of the gain matrix ``‖Δ[Kp Kd]‖_F``. A run that diverged is measured over the samples
    before its divergence, which ``diverged_sample``, ``diverged_t`` and ``diverged_cause``
    (an index into ``CAUSES``) give (−1, NaN, −1 when it did not)."""
    where = run.divergence
    run = run.before_divergence()
    e = run.x - run.x_d
    obs = run.x_hat - run.x
    after = run.t >= 1.0
    transient = run.t < TRANSIENT_S
    with np.errstate(over="ignore", invalid="ignore"):
        gain_change = np.linalg.norm(np.diff(np.vstack([run.Kp, run.Kd]), axis=1), axis=0)
    return {
        "rms_position": _rms(e[:n]),
        "rms_position_after_1s": _rms(e[:n], after),
        "rms_position_transient": _rms(e[:n], transient),
        "rms_position_steady": _rms(e[:n], ~transient),
        "rms_velocity": _rms(e[n:]),
        "rms_velocity_transient": _rms(e[n:], transient),
        "rms_velocity_steady": _rms(e[n:], ~transient),
        "chatter_torque": chatter(run.tau),
        "chatter_gain": float(_rms(gain_change[None])[0]),
        "rms_observer_position": _rms(obs[:n]),
        "rms_observer_velocity": _rms(obs[n:]),
        # −∞ for no samples: the identity of the maximum over seeds.
        "max_abs_torque": np.max(np.abs(run.tau), axis=1, initial=-np.inf),
        "saturated_samples": int(np.count_nonzero(run.status.astype(np.int64) & saturated_bit)),
        "diverged": where is not None,
        "diverged_sample": -1 if where is None else where["sample"],
        "diverged_t": np.nan if where is None else where["t"],
        "diverged_cause": -1 if where is None else CAUSES.index(where["cause"]),
    }


def _finite_or_none(values):
    return [float(v) if np.isfinite(v) else None for v in np.atleast_1d(values)]


def seed_result(seed: int, *, data: dict, source: str, law: str, observer: str | None,
                model: tuple[str, str], keep_run: bool) -> dict:
    """One seed of a campaign (plain-data arguments, so it runs on any worker): its metrics,
    and with ``keep_run`` the run's series as ``run.<field>``."""
    gen = worker_model(model)
    run = run_seed(gen, Scenario(data=data, source=source), law, seed, observer=observer)
    out = metrics(run, gen.n, gen.manifest["layouts"]["status_bits"]["saturated"])
    if keep_run:
        out |= {f"run.{f.name}": getattr(run, f.name) for f in fields(Run)}
    return out


def seed_task(gen: GeneratedModel, scenario: Scenario, law: str, *, observer: str | None = None,
              keep_run: bool = False) -> tuple[partial, str]:
    """The campaign task of :func:`seed_result` and its identity (the checkpoint key)."""
    loop_suffix(gen, law, observer or scenario.data["observer"])   # fail here, not in each worker
    model = model_reference(gen)
    task = partial(seed_result, data=scenario.data, source=scenario.source, law=law,
                   observer=observer, model=model, keep_run=keep_run)
    # Runs end where they diverge: a checkpoint of runs that did not is another campaign's.
    key = json.dumps({"job": "simulate", "scenario": scenario.data, "law": law,
                      "observer": observer, "model": model, "keep_run": keep_run,
                      "ends": "at divergence"}, sort_keys=True)
    return task, key


def simulate(scenario: Scenario, law: str, *, seeds: int = 5, base_seed: int = 0,
             observer: str | None = None, model: str | None = None, progress: bool = True,
             keep_runs: bool = False, executor: str = "auto", chunk_size: int | None = None,
             scheduler: str | None = None, workers: int | None = None, checkpoint=None,
             resume: bool = False) -> dict:
    """Run ``seeds`` seeds and summarise them (the ``itogen simulate --json`` schema).

    The seeds run as a campaign (:func:`runtime.core.campaign.run_campaign`, whose options the
    last keywords are): on local processes when that pays, bit-identical to
    ``executor="serial"`` whatever the executor.
    """
    if law not in LAWS:
        raise ItogenError(f"unknown law {law!r}; use one of {', '.join(LAWS)}")
    if seeds < 1:
        raise ItogenError.naming("{seeds} must be at least 1")
    source = model or scenario.data["model"]
    gen = load(source, groups=loop_groups(read_manifest(resolve_folder(source)), law,
                                          observer or scenario.data["observer"]))
    task, key = seed_task(gen, scenario, law, observer=observer, keep_run=keep_runs)
    items = [int(base_seed) + k for k in range(seeds)]
    start = time.perf_counter()
    per_seed = run_campaign(task, items, task_key=key, chunk_size=chunk_size,
                            executor=executor, scheduler=scheduler, workers=workers,
                            checkpoint=checkpoint, resume=resume, progress=progress,
                            label=f"simulate {scenario.name} {law}")
    wall = time.perf_counter() - start
    summary = summarise(scenario, law, per_seed, seeds=items)
    summary["wall_time_s"] = wall
    summary["samples_per_s"] = seeds * scenario.n_samples / wall
    if keep_runs:
        summary["_runs"] = [Run(**{f.name: m[f"run.{f.name}"] for f in fields(Run)})
                            for m in per_seed]
    return summary


def summarise(scenario: Scenario, law: str, per_seed: list[dict], *,
              seeds: list[int] | None = None) -> dict:
    """Mean and std over seeds of each metric, worst torque, counts, where and why each seed
    that diverged did (``seeds``: the seed of each result, default 0, 1, …), and the
    scenario's values (JSON-ready)."""
    summary = {"scenario": scenario.name, "law": law, "seeds": len(per_seed)}
    for key in PER_JOINT + ("chatter_gain",):
        stack = np.array([m[key] for m in per_seed])
        with np.errstate(invalid="ignore", over="ignore"):
            mean, std = _finite_or_none(np.mean(stack, axis=0)), \
                _finite_or_none(np.std(stack, axis=0))
        summary[key] = ({"mean": mean, "std": std} if key in PER_JOINT
                        else {"mean": mean[0], "std": std[0]})
    summary["max_abs_torque"] = _finite_or_none(np.max([m["max_abs_torque"] for m in per_seed],
                                                       axis=0))
    summary["saturated_samples"] = int(sum(m["saturated_samples"] for m in per_seed))
    summary["diverged"] = int(sum(m["diverged"] for m in per_seed))
    seeds = range(len(per_seed)) if seeds is None else seeds
    summary["diverged_runs"] = [
        {"seed": int(seed), "sample": int(m["diverged_sample"]), "t": float(m["diverged_t"]),
         "cause": CAUSES[m["diverged_cause"]]}
        for seed, m in zip(seeds, per_seed, strict=True) if m["diverged"]]
    summary["scenario_data"] = json.loads(json.dumps(scenario.data))
    return summary
