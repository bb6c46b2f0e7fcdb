"""Random inputs of the generated functions, drawn as a scenario would give them (a smooth
reference, a covariance like test-a.toml's P(0), noise of the stated size), so that every output
is finite and a comparison exercises the normal paths of the observers and gain laws."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np

from itogen.runtime.core import loader

#: Relative tolerance of the comparisons, and draws per function.
RTOL = 1e-12
N_DRAWS = 5

#: Scalar inputs and packed ``ctrl`` entries by name, as runtime/core/scenarios/test-a.toml sets
#: them; E is "matched" there, n(ω0⁴ + 4ζ0²ω0²), computed per model in :meth:`Draw.value`.
SCALARS = {"dt": 1e-3, "sigma_w": 1e-3, "r_var": 1e-7, "omega0": 20.0, "zeta0": 0.7,
           "tau_max": 0.45, "eps_gain": 1e-18, "omega_c": 2 * np.pi * 50, "zeta_c": 0.9,
           "lp_omega_c": 2 * np.pi * 50, "lp_zeta_c": 0.9, "sigma_e": 1e-3}



def covariance(rng, n):
    """A random SPD 2n × 2n covariance near test-a.toml's P(0) = diag(1e-6 I, 1e-4 I)."""
    d = np.sqrt(np.array([1e-6] * n + [1e-4] * n))
    A = rng.uniform(-0.1, 0.1, size=(2 * n, 2 * n))
    return d[:, None] * (np.eye(2 * n) + (A + A.T) / 2) * d[None, :]


class Draw:
    """One consistent random operating point of a model: reference, state, covariance."""

    def __init__(self, rng, manifest):
        self.rng, self.manifest, self.n = rng, manifest, manifest["n"]
        lo, hi = np.array(manifest["q_lower"]), np.array(manifest["q_upper"])
        # Near the middle of the range, like test-a.toml's reference (offset 0, amplitude 0.3).
        self.q_c = (lo + hi) / 2 + 0.1 * (hi - lo) * rng.uniform(-1, 1, self.n)
        self.amplitude = rng.uniform(0.05, 0.3, self.n)
        self.P = covariance(rng, self.n)
        w, z = SCALARS["omega0"], SCALARS["zeta0"]
        self.scalars = {**SCALARS, "E": self.n * (w**4 + 4 * z**2 * w**2)}

    def reference(self, columns, shift=0):
        """x_d (2n × columns) and qddot_d: q_c + a sin(2π·0.5 t), t = (k + shift) dt."""
        w = np.pi
        t = SCALARS["dt"] * (np.arange(columns)[None, :] + shift)
        a = self.amplitude[:, None]
        return (np.vstack([self.q_c[:, None] + a * np.sin(w * t), a * w * np.cos(w * t)]),
                -a * w**2 * np.sin(w * t))

    def state(self, columns=1):
        """A state near the reference start, (2n, columns)."""
        x_d = self.reference(1)[0]
        return x_d + self.rng.normal(scale=[[1e-3]] * self.n + [[1e-2]] * self.n,
                                     size=(2 * self.n, columns))

    def gain(self):
        """[Kp Kd] of the fixed law at the SCALARS ω0, ζ0."""
        w, z = SCALARS["omega0"], SCALARS["zeta0"]
        return np.hstack([w**2 * np.eye(self.n), 2 * z * w * np.eye(self.n)])

    def packed(self, layout):
        """A packed vector (``ctrl``, closed-loop state ``s0``) from its manifest layout."""
        n, parts = self.n, []
        x = self.state().ravel()
        for name, size in layout:
            if name in self.scalars:
                value = np.full(size, self.scalars[name])
            elif name in ("x", "x_hat"):
                value = x
            elif name == "P":
                value = self.P.ravel(order="F")
            elif name == "Q_t":
                value = np.eye(2 * n).ravel(order="F")
            elif name in ("wb_kp", "wb_kd"):  # test-a.toml: kp = [1.79, 0.6], kd = [0.03, 0.001]
                value = (1.0 if name == "wb_kp" else 0.01) * self.rng.uniform(0.5, 2.0, size)
            elif name == "K_prev":
                value = self.gain().ravel(order="F")
            else:
                value = np.zeros(size)
            parts.append(np.asarray(value, float).reshape(size))
        return np.concatenate(parts)

    def value(self, name, shape):
        """A value of one input, plausible for its name; unknown names get small normals."""
        rows, columns = shape
        n, manifest, rng = self.n, self.manifest, self.rng
        layouts = manifest.get("layouts", {})
        if name == "theta" and rows == len(manifest["theta_nominal"]):
            nominal = np.array(manifest["theta_nominal"])
            width = np.array(manifest["theta_halfwidth"])
            width = np.where(width > 0, width, 0.05 * np.abs(nominal))
            theta = nominal + 0.2 * width * rng.uniform(-1, 1, size=nominal.size)
            return np.tile(theta[:, None], (1, columns))
        if name in self.scalars and rows == 1:
            return np.full(shape, self.scalars[name])
        if name in ("q", "q0", "z") and rows == n:
            return self.state(columns)[:n]
        if name in ("x", "x_hat", "x_post", "x_prev", "q") and rows == 2 * n:
            return self.state(columns)
        if name[:2] in ("qs", "qm") and name[2:].isdigit() and rows == n:
            return self.reference(columns, shift=int(name[2:]))[0][:n]  # samples k, k+1, k+2
        if name == "x_d":
            return self.reference(columns)[0]
        if name == "qddot_d":
            return self.reference(columns)[1]
        if name in ("P", "P_post") and rows == columns:
            if self.P.shape == shape:
                return self.P
            A = rng.normal(scale=0.03, size=shape)           # another state's: SPD, P-sized
            return A @ A.T + 1e-3 * np.eye(rows)
        if name == "x_hat" and rows == 3 * n:                # [q; q̇; τ_ext]
            return np.vstack([self.state(columns), rng.normal(scale=0.05, size=(n, columns))])
        if name in ("S", "Q_t") and rows == columns:
            return np.eye(rows) + 0.1 * np.diag(rng.uniform(size=rows))
        if name in ("K_prev", "K") and shape == (n, 2 * n):
            return self.gain()
        if name in ("Kp", "Kd") and rows == n and columns % n == 0:
            K = self.gain()[:, :n] if name == "Kp" else self.gain()[:, n:]
            return np.tile(K, (1, columns // n))
        if name == "ctrl" and "ctrl" in layouts:
            return self.packed(layouts["ctrl"])
        if name == "s0" and "loop_state" in layouts:
            return self.packed(layouts["loop_state"])
        if name in ("v", "w", "W2"):  # standard normal; the Functions scale them
            return rng.normal(size=shape)
        if name == "tau_mo2":
            return rng.normal(scale=0.05, size=shape)
        return rng.normal(scale=0.1, size=shape)


def draws(manifest, fn_name, seed):
    """``N_DRAWS`` random argument lists of a manifest function."""
    rng = np.random.default_rng(seed)
    inputs = manifest["functions"][fn_name]["inputs"]
    for _ in range(N_DRAWS):
        draw = Draw(rng, manifest)
        yield [draw.value(port["name"], tuple(port["shape"])) for port in inputs]


def serialized(folder: Path, manifest: dict, fn_name: str) -> ca.Function:
    """The Function from the serialized bundle; a map/mapaccum the way the loader rebuilds it."""
    return loader.load_serialized(folder, fn_name, manifest)


def signature(fn: ca.Function) -> dict:
    """Names and shapes of a Function's ports, as the manifest records them."""
    def ports(count, name, sparsity):
        return [{"name": name(i), "shape": list(sparsity(i).shape)} for i in range(count)]

    return {"inputs": ports(fn.n_in(), fn.name_in, fn.sparsity_in),
            "outputs": ports(fn.n_out(), fn.name_out, fn.sparsity_out)}


def outputs(fn, args) -> list[np.ndarray]:
    out = fn.call([ca.DM(a) for a in args])
    return [np.array(v) for v in out]


def assert_same_outputs(name, reference, candidate, what):
    """Equal to 1e-12 of each output's scale; bit for bit where the reference is not finite.

    The thesis law (3.30) diverges on the Phantom, so a 1000-sample closed-loop chunk can
    end in inf/NaN. Past divergence any rounding difference is amplified without bound, so there
    the only meaningful criterion is exact agreement, which holds: the C is compiled with
    -std=c99 (no floating-point contraction) and runs the same IEEE operations as the VM.
    """
    for k, (ref, got) in enumerate(zip(reference, candidate, strict=True)):
        assert ref.shape == got.shape, f"{name} output {k} ({what}): shape"
        if not np.all(np.isfinite(ref)):
            assert np.isfinite(ref).any(), f"{name} output {k} ({what}): no finite value at all"
            assert np.array_equal(ref, got, equal_nan=True), \
                f"{name} output {k} ({what}): diverged run not reproduced exactly"
            continue
        scale = np.abs(ref).max(initial=0.0)
        err = np.abs(got - ref).max(initial=0.0)
        assert err <= RTOL * scale, \
            f"{name} output {k} ({what}): error {err:.3e}, scale {scale:.3e}"
