"""Sensitivity and robustness of the closed loop (thesis Ch. 5).

Predicted mean-square error E‖ξ‖² of ξ = [x − x̂; x − x_d] from the generated exact
linearisation, its split X1…X4 (5.23) and gradients, the bounds (5.24–5.28), the printed drift
matrix A_t (5.9) against the exact one, Monte Carlo validation and the worst case over the
Table 4.2 box. The perturbed case is: gains ω0 → (1 + δ_gain) ω0 and the robot's θ = θ₀ + s·hw
(the controller keeps θ₀).
"""

from __future__ import annotations

import copy
import json

import numpy as np

from itogen.runtime.control.simulate import CAUSES, chunk_divergence, divergence_text, initial_state
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.loader import GeneratedModel
from itogen.runtime.core.memo import Memo
from itogen.runtime.core.scenario import Scenario
from itogen.symbolic.sensitivity.error_dynamics import (
    LAWS,  # the laws whose Chapter 5 functions are generated
)

#: The perturbed case: relative change of ω0 and position in the ± box (1 = upper corner).
GAIN_PERTURBATION = 0.1
THETA_PERTURBATION = 1.0
AFTER = 1.0   # [s] averages are over t ≥ 1 s (the transient excluded)


def _check_law(gen, law):
    if law not in LAWS or f"mse_horizon_{law}" not in gen.function_names:
        raise ItogenError(f"sensitivity is generated for the laws {', '.join(LAWS)} of "
                          f"models with sensitivity=True; not {law!r} on {gen.name}")


def with_gain(scenario: Scenario, scale: float) -> Scenario:
    """The scenario with ω0 multiplied by ``scale`` (the fixed gains scale with it)."""
    sc = copy.deepcopy(scenario)
    sc.data["gain"]["omega0"] *= scale
    return sc


def horizon_inputs(gen: GeneratedModel, scenario: Scenario, law: str):
    """Reference, initial state (Σ0 = 0: x(0) = x̂(0) = x_d(0) exactly) and weights."""
    K = gen.manifest["functions"][f"mse_horizon_{law}"]["inputs"][1]["shape"][1]
    if scenario.n_samples != K:
        raise ItogenError(f"sensitivity needs a {K}-sample scenario (duration "
                          f"{K * scenario.data['dt']:g} s); this one has {scenario.n_samples}")
    t = np.arange(K) * scenario.data["dt"]
    x_d, qddot_d = scenario.reference(t)
    s0 = initial_state(gen, scenario, x_d[:, 0])
    n_sigma = (4 * gen.n) ** 2
    weights = (t >= AFTER).astype(float)
    return np.concatenate([s0, np.zeros(n_sigma)]), x_d, qddot_d, weights / weights.sum(), t


def _memo(compute, gen, scenario, law, theta_plant, memo: Memo | None) -> dict:
    """``compute(gen, scenario, law, theta_plant)``, once per case in ``memo`` (a horizon of
    10⁴ samples, 0.25 s; an adjoint sweep, ~3 s: the terms, the gradient check, the bounds'
    linearity test and the figure ask for some of the same cases); afresh without one."""
    if memo is None:
        return compute(gen, scenario, law, theta_plant)
    key = (f"sensitivity.{compute.__name__}", str(gen.folder), gen.compiled,
           json.dumps(scenario.data, sort_keys=True), law, theta_plant.tobytes())
    return dict(memo.get(key, lambda: compute(gen, scenario, law, theta_plant)))


def predict(gen, scenario, law, theta_plant=None, *, memo: Memo | None = None) -> dict:
    """Predicted time-averaged E‖ξ‖² (t ≥ 1 s): noise (covariance) and mean parts; once per
    case in ``memo``."""
    theta_plant = gen.theta_nominal if theta_plant is None else np.asarray(theta_plant, float)
    return _memo(_predict, gen, scenario, law, theta_plant, memo)


def _predict(gen, scenario, law, theta_plant) -> dict:
    state0, x_d, qddot_d, weights, _ = horizon_inputs(gen, scenario, law)
    ctrl = scenario.ctrl_vector(gen.manifest["layouts"]["ctrl"], gen.n)
    out = gen.fast(f"mse_horizon_{law}")(state0=state0, x_d=x_d, qddot_d=qddot_d, ctrl=ctrl,
                                         theta_plant=theta_plant, theta=gen.theta_nominal)
    c, m = float(weights @ np.ravel(out["mse_cov"])), float(weights @ np.ravel(out["mse_mean"]))
    if not np.isfinite(c + m):
        raise ItogenError(f"the predicted E‖ξ‖² of {scenario.name}, law {law}, is not finite "
                          f"(noise part {c:.3g}, mean part {m:.3g}): the linearised loop's "
                          "covariance or mean error overflows over the horizon")
    return {"mse": c + m, "cov": c, "mean": m}


def gradient(gen, scenario, law, theta_plant, *, whole: bool = False,
             memo: Memo | None = None) -> dict:
    """d Tr(TΣTᵀ)/d(ω0, ζ0, θ) by the adjoint: ``mse_horizon``'s forward sweep, then the
    generated backward sweep ``mse_adjoint`` over the samples in reverse order. ``whole``: of
    the whole E‖ξ‖², the mean part ‖ξ̄‖² with it (under ``"cov"`` then). Once per case in
    ``memo``."""
    result = _memo(_gradient, gen, scenario, law, np.asarray(theta_plant, float), memo)
    if whole:
        result = dict(result["whole"])
    result.pop("whole", None)
    return {**result, "theta": result["theta"].copy()}


def _gradient(gen, scenario, law, theta_plant) -> dict:
    """The noise part's gradient and, where ``mse_mean_adjoint`` is generated, the whole
    E‖ξ‖²'s (``"whole"``): the mean part's own sweep goes over the loop states alone, on the
    same forward sweep."""
    state0, x_d, qddot_d, weights, _ = horizon_inputs(gen, scenario, law)
    ctrl = scenario.ctrl_vector(gen.manifest["layouts"]["ctrl"], gen.n)
    out = gen.fast(f"mse_horizon_{law}")(state0=state0, x_d=x_d, qddot_d=qddot_d, ctrl=ctrl,
                                         theta_plant=theta_plant, theta=gen.theta_nominal)
    entering = np.column_stack([state0, out["state"][:, :-1]])   # the state each sample starts in
    back = slice(None, None, -1)
    sweep = {"x_d": x_d[:, back], "qddot_d": qddot_d[:, back], "weight": weights[back],
             "ctrl": ctrl, "theta_plant": theta_plant, "theta": gen.theta_nominal}
    noise = _read_carry(gen, gen.fast(f"mse_adjoint_{law}")(
        carry0=np.zeros(state0.size + ctrl.size + theta_plant.size), state=entering[:, back],
        **sweep)["carry"], state0.size, weights @ np.ravel(out["mse_cov"]))
    if f"mse_mean_adjoint_{law}" not in gen.function_names:
        return noise
    n_loop = state0.size - (4 * gen.n) ** 2
    mean = _read_carry(gen, gen.fast(f"mse_mean_adjoint_{law}")(
        carry0=np.zeros(n_loop + ctrl.size + theta_plant.size), state=entering[:n_loop, back],
        **sweep)["carry"], n_loop, weights @ np.ravel(out["mse_mean"]))
    return {**noise, "whole": {key: noise[key] + mean[key] for key in noise}}


def _read_carry(gen, carry, n_state, value) -> dict:
    """A sweep's last carry [λ; g_ctrl; g_θ] as the value and its gradients by name."""
    carry = np.ravel(carry)
    k, n_ctrl = _ctrl_index(gen), sum(size for _, size in gen.manifest["layouts"]["ctrl"])
    g_ctrl, g_theta = carry[n_state:n_state + n_ctrl], carry[n_state + n_ctrl:]
    return {"cov": float(value), "omega0": float(g_ctrl[k["omega0"]]),
            "zeta0": float(g_ctrl[k["zeta0"]]), "theta": g_theta.copy()}


def _ctrl_index(gen):
    index, k = {}, 0
    for name, size in gen.manifest["layouts"]["ctrl"]:
        index[name] = k
        k += size
    return index


def gradient_differences(gen, scenario, law, theta_plant, *, rel_step=1e-4,
                         memo: Memo | None = None) -> list:
    """Central differences of the compiled prediction's noise part: in ω0 and ζ0 each, and
    in θ along two random directions; ``(key, fd)`` with key ``"omega0"``, ``"zeta0"`` or the
    direction. They need no gradient, so they can run while its library compiles."""
    differences = []
    for key, scale in (("omega0", scenario.data["gain"]["omega0"]),
                       ("zeta0", scenario.data["gain"]["zeta0"])):
        h = rel_step * scale
        up, down = copy.deepcopy(scenario), copy.deepcopy(scenario)
        up.data["gain"][key] += h
        down.data["gain"][key] -= h
        differences.append((key, (predict(gen, up, law, theta_plant, memo=memo)["cov"]
                                  - predict(gen, down, law, theta_plant, memo=memo)["cov"])
                                 / (2 * h)))
    # θ along two random directions (scaled per entry): each is 2 predictions of the
    # 10⁴-sample horizon instead of 2 per entry; a wrong entry changes g·v almost surely.
    rng = np.random.default_rng(7)
    scale = np.maximum(np.abs(theta_plant), 1e-3)
    for _ in range(2):
        v = rng.standard_normal(theta_plant.size) * scale
        h = rel_step
        plus, minus = theta_plant + h * v, theta_plant - h * v
        differences.append((v, (predict(gen, scenario, law, plus, memo=memo)["cov"]
                                - predict(gen, scenario, law, minus, memo=memo)["cov"])
                            / (2 * h)))
    return differences


def gradient_check(gen, scenario, law, theta_plant, *, rel_step=1e-4,
                   memo: Memo | None = None) -> float:
    """Max relative error of the AD gradient against :func:`gradient_differences`."""
    if f"mse_adjoint_{law}" not in gen.function_names:
        raise ItogenError(f"no generated gradient for law {law!r}")
    differences = gradient_differences(gen, scenario, law, theta_plant, rel_step=rel_step,
                                       memo=memo)
    ad = gradient(gen, scenario, law, theta_plant, memo=memo)
    errors = [abs((ad[key] if isinstance(key, str) else float(ad["theta"] @ key)) - fd)
              / max(abs(fd), 1e-300) for key, fd in differences]
    return float(max(errors))


def terms(gen, scenario, law, theta_plant, gain_scale, *, memo: Memo | None = None) -> dict:
    """X1…X4 of (5.23) for the perturbed case. X2 is the first-order term in the gain change,
    d Tr(TΣTᵀ)/dω0 · δω0: by the generated adjoint where there is one, else by central
    differences of the compiled prediction (``X2_method`` says which)."""
    X1 = predict(gen, scenario, law, theta_plant, memo=memo)["cov"]
    total = predict(gen, with_gain(scenario, gain_scale), law, theta_plant, memo=memo)
    d_omega = (gain_scale - 1) * scenario.data["gain"]["omega0"]
    slope, method = cov_slope_omega0(gen, scenario, law, theta_plant, memo=memo)
    X2 = slope * d_omega
    return {"X1": X1, "X2": X2, "X3": total["cov"] - X1 - X2, "X4": total["mean"],
            "total": total["mse"], "X2_method": method}


def cov_slope_omega0(gen, scenario, law, theta_plant, *, rel_step=1e-4,
                     memo: Memo | None = None):
    """d Tr(TΣTᵀ)/dω0 and how it was computed (adjoint AD, or central differences)."""
    if f"mse_adjoint_{law}" in gen.function_names:
        return (gradient(gen, scenario, law, theta_plant, memo=memo)["omega0"],
                "AD (generated adjoint)")
    h = rel_step
    up = predict(gen, with_gain(scenario, 1 + h), law, theta_plant, memo=memo)["cov"]
    down = predict(gen, with_gain(scenario, 1 - h), law, theta_plant, memo=memo)["cov"]
    return (up - down) / (2 * h * scenario.data["gain"]["omega0"]), "central differences"


def rest_linearisation(gen, scenario, law, *, samples: int = 2000) -> dict:
    """The noise-free loop held at a reference at rest for ``samples`` samples, then linearised
    (mse_step's Φ of z = [x; x̂]): a steady-state covariance exists only if ρ(Φ) < 1."""
    n = gen.n
    rest = copy.deepcopy(scenario)
    rest.data["reference"]["amplitude"] = [0.0] * n
    ctrl = rest.ctrl_vector(gen.manifest["layouts"]["ctrl"], n)
    x_d = np.concatenate([np.asarray(rest.data["reference"]["offset"]), np.zeros(n)])
    s = initial_state(gen, rest, x_d)
    state = np.concatenate([s, np.zeros((4 * n) ** 2)])
    step = gen.fast(f"mse_step_{law}")
    for _ in range(samples):
        out = step(state=state, x_d=x_d, qddot_d=np.zeros(n), ctrl=ctrl,
                   theta_plant=gen.theta_nominal, theta=gen.theta_nominal)
        state, Phi = np.ravel(out["state_next"]), out["Phi"]
    k_prev = state[s.size - n * 2 * n:s.size]
    return {"spectral_radius": float(np.max(np.abs(np.linalg.eigvals(np.asarray(Phi))))),
            "gain_norm": float(np.linalg.norm(k_prev)), "seconds": samples * rest.data["dt"]}


def seed_mse(seed: int, *, data: dict, source: str, law: str, model, theta_plant) -> dict:
    """One Monte Carlo run (plain-data arguments, so any campaign worker can run it): the
    time-averaged ‖ξ‖² over t ≥ 1 s; NaN, with the sample and cause (an index into
    :data:`runtime.control.simulate.CAUSES`), for a run that stopped where it turned
    non-finite."""
    from itogen.runtime.core.campaign import worker_model

    gen = worker_model(model)
    scenario = Scenario(data=data, source=source)
    n, lay = gen.n, gen.manifest["layouts"]
    sim = gen.fast(f"closed_loop_sim_{law}")
    chunk, n_sub, K = lay["chunk"], lay["n_sub"], scenario.n_samples
    t = np.arange(K) * scenario.data["dt"]
    x_d, qddot_d = scenario.reference(t)
    ctrl = scenario.ctrl_vector(lay["ctrl"], n)
    rng = np.random.default_rng(seed)
    v, w = rng.standard_normal((n, K)), rng.standard_normal((n * n_sub, K))
    s = initial_state(gen, scenario, x_d[:, 0])
    states = [s[:, None]]
    for c in range(0, K, chunk):
        cols = slice(c, c + chunk)
        out = sim(s0=s, x_d=x_d[:, cols], qddot_d=qddot_d[:, cols], v=v[:, cols],
                  w=w[:, cols], ctrl=ctrl, theta_plant=np.asarray(theta_plant, float),
                  theta=gen.theta_nominal)
        found = chunk_divergence(lay, out["y"], out["s"], min(chunk, K - c), q_limit=None)
        if found is not None:
            return {"mse": np.nan, "diverged_sample": c + found[0], "diverged_cause": found[1]}
        states.append(out["s"])
        s = out["s"][:, -1]
    z = np.hstack(states)[: 4 * n, :K]
    xi = np.vstack([z[:2 * n] - z[2 * n:], z[:2 * n] - x_d])
    return {"mse": float(np.mean(np.sum(xi[:, t >= AFTER] ** 2, axis=0))),
            "diverged_sample": -1, "diverged_cause": -1}


def measured_mse(gen, scenario, law, theta_plant, seeds, *, base_seed=0,
                 campaign: dict | None = None) -> np.ndarray:
    """Time-averaged ‖ξ‖² (t ≥ 1 s) of closed-loop runs, one per seed, run as a campaign
    (``campaign``: the options of :func:`runtime.core.campaign.run_campaign`); a run that is
    not finite is refused (:class:`ItogenError`, naming its seed)."""
    import json
    from functools import partial

    from itogen.runtime.core.campaign import model_reference, run_campaign

    model = model_reference(gen)
    theta_plant = [float(v) for v in np.asarray(theta_plant, float)]
    task = partial(seed_mse, data=scenario.data, source=scenario.source, law=law, model=model,
                   theta_plant=theta_plant)
    key = json.dumps({"job": "sensitivity", "scenario": scenario.data, "law": law,
                      "model": model, "theta_plant": theta_plant, "ends": "at divergence"},
                     sort_keys=True)
    options = {"progress": False, **(campaign or {})}
    seeds = list(range(base_seed, base_seed + seeds))
    results = run_campaign(task, seeds, task_key=key, label=f"sensitivity {scenario.name}",
                           **options)
    for seed, r in zip(seeds, results, strict=True):
        if not np.isfinite(r["mse"]):
            k = r["diverged_sample"]
            why = (divergence_text(k, k * scenario.data["dt"], CAUSES[r["diverged_cause"]])
                   if k >= 0 else "has a mean ‖ξ‖² that is not finite")
            raise ItogenError(f"the Monte Carlo run of {scenario.name}, law {law}, seed {seed} "
                              f"{why}; E‖ξ‖² cannot be estimated")
    return np.array([r["mse"] for r in results])
