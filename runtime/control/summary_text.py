"""The terminal text of ``itogen simulate``: the summary over seeds, and a line per seed that
diverged."""

from __future__ import annotations

from itogen.runtime.control.simulate import divergence_text


def divergence_lines(summary: dict) -> list[str]:
    """One line per diverged seed: ``seed 3 diverged at t = 1.234 s (sample 1234): …``."""
    return [f"seed {r['seed']} {divergence_text(r['sample'], r['t'], r['cause'])}"
            for r in summary["diverged_runs"]]


def format_summary(s: dict) -> str:
    """A few lines of the simulation summary for a terminal."""
    def pair(key):
        mean, std = s[key]["mean"], s[key]["std"]
        return ", ".join("diverged" if m is None else f"{m:.3e} ± {d:.1e}"
                         for m, d in zip(mean, std))

    def scalar(key):
        m, d = s[key]["mean"], s[key]["std"]
        return "diverged" if m is None else f"{m:.3e} ± {d:.1e}"

    runs = s["diverged_runs"]
    diverged = ([f"  diverged: seed{'s' * (len(runs) > 1)} "
                 + ", ".join(str(r["seed"]) for r in runs)
                 + f", first at t = {min(r['t'] for r in runs):.6g} s; their metrics cover "
                 "the samples before they diverged"] if runs else [])
    return "\n".join([
        f"{s['scenario']} / {s['law']}: {s['seeds']} seeds, {s['diverged']} diverged, "
        f"{s['saturated_samples']} saturated samples", *diverged,
        f"  RMS position error [rad]:      {pair('rms_position')}",
        f"  RMS position error, t ≥ 1 s:   {pair('rms_position_after_1s')}",
        f"  RMS velocity error [rad/s]:    {pair('rms_velocity')}",
        f"  RMS observer position [rad]:   {pair('rms_observer_position')}",
        f"  torque chatter [N·m/sample]:   {pair('chatter_torque')}",
        f"  gain chatter ‖Δ[Kp Kd]‖_F:     {scalar('chatter_gain')}",
        f"  {s['samples_per_s']:.3g} samples/s, {s['wall_time_s']:.2f} s",
    ])
