"""Master–slave records: simulate them with the generated slave model (6.9), read and write
them as CSV or NPZ (docs/estimation.md), refusing bad data with one line that says what is wrong."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from itogen.runtime.core.csv_table import (
    DataError,
    check_data_path,
    header_problems,
    numbers,
    read_table,
    uniform_dt,
)
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.fastcall import chunked_call
from itogen.runtime.core.loader import GeneratedModel
from itogen.runtime.core.scenario import Scenario


@dataclass
class Record:
    """A master–slave record, columns = samples: qm, qs, tau (n × N) at spacing dt.

    ``tau`` is the master torque τ_mo. ``truth`` (optional) holds the simulation's Kp, Kd,
    sigma_e and the environment noise W (n × N, W[:, k] drives q_s[k]).
    """

    dt: float
    qm: np.ndarray
    qs: np.ndarray
    tau: np.ndarray
    truth: dict | None = None
    t: np.ndarray | None = None
    #: Where it was read from (a file's path), for the messages that refuse it.
    source: str = "the record"

    @property
    def n(self) -> int:
        return self.qm.shape[0]

    @property
    def samples(self) -> int:
        return self.qm.shape[1]


@dataclass(frozen=True)
class Master:
    """The prescribed master of a record: time ``t`` [s] (N), positions ``qm`` [rad] and its
    torque ``tau`` [N·m] (n × N). The records of a Monte Carlo share it: only W differs."""

    t: np.ndarray
    qm: np.ndarray
    tau: np.ndarray


def master_motion(gen: GeneratedModel, scenario: Scenario, N: int, theta=None) -> Master:
    """The prescribed master over N samples and its torque τ_mo (inverse dynamics, 6.6), with
    the model's θ (default its nominal); as long to compute as a record's slave, so a caller
    that simulates many records computes it once and passes it to :func:`simulate_record`."""
    d = scenario.data
    n, dt = gen.n, d["dt"]
    theta = gen.theta_nominal if theta is None else np.asarray(theta, float)
    t = np.arange(N) * dt
    qm = scenario.reference(t, "master")[0][:n]
    tau = np.empty((n, N))
    tau[:, 2:] = chunked_call(gen, "master_torque",
                              {"qm0": qm[:, :-2], "qm1": qm[:, 1:-1], "qm2": qm[:, 2:]},
                              {"dt": dt, "theta": theta}, reduce=False)["tau_mo2"]
    tau[:, :2] = tau[:, 2:3]            # τ_mo[0], τ_mo[1] drive nothing in (6.9)
    return Master(t, qm, tau)


def simulate_record(gen: GeneratedModel, scenario: Scenario, *, samples: int | None = None,
                    seed: int = 0, theta=None, master: Master | None = None) -> Record:
    """A master–slave record: prescribed master, slave by (6.9) with W ~ N(0, I) from ``seed``.
    ``master``: :func:`master_motion` of the same model, scenario, samples and θ, computed
    once for many records (default: computed here)."""
    d = scenario.data
    N = int(d["samples"] if samples is None else samples)
    if N < 3:
        given = "{samples}" if samples is not None else f"scenario {scenario.name}'s samples"
        raise ItogenError.naming(f"{given} must be at least 3 (a record's length), not {N}")
    n, dt = gen.n, d["dt"]
    theta = gen.theta_nominal if theta is None else np.asarray(theta, float)
    if master is None:
        master = master_motion(gen, scenario, N, theta)
    elif master.t.size != N:
        raise ValueError(f"a master of {master.t.size} samples for a record of {N}")
    t, qm, tau = (a.copy() for a in (master.t, master.qm, master.tau))
    rng = np.random.default_rng(seed)
    W = np.zeros((n, N))
    W[:, 2:] = rng.standard_normal((n, N - 2))
    Kp, Kd = (np.array(d["gains"][k]) for k in ("Kp", "Kd"))
    qs = np.empty((n, N))
    qs[:, :2] = qm[:, :2]
    sim = gen.fast("slave_sim")
    chunk = int(sim.in_shapes[1][1])
    state = np.concatenate([qs[:, 0], qs[:, 1]])
    per_sample = {"qm0": qm[:, :-2], "qm1": qm[:, 1:-1], "tau_mo2": tau[:, 2:], "W2": W[:, 2:]}
    for start in range(0, N - 2, chunk):
        stop = min(start + chunk, N - 2)
        cols = {k: a[:, start:stop] for k, a in per_sample.items()}
        if stop - start < chunk:   # pad the last chunk; the padded steps are discarded
            cols = {k: np.pad(c, ((0, 0), (0, chunk - c.shape[1])), mode="edge")
                    for k, c in cols.items()}
        out = sim(q0=state, **cols, Kp=Kp, Kd=Kd, dt=dt, sigma_e=d["sigma_e"], theta=theta)["q"]
        out = out[:, : stop - start]
        qs[:, start + 2:stop + 2] = out[n:]
        state = out[:, -1]
    return Record(dt=dt, qm=qm, qs=qs, tau=tau, t=t,
                  truth={"Kp": Kp, "Kd": Kd, "sigma_e": d["sigma_e"], "W": W})


def first_non_finite(arrays: dict[str, np.ndarray]) -> tuple[str, int, int] | None:
    """(name, joint, sample) of the first sample at which one of ``arrays`` (rows × samples,
    all as long) is not finite, the first such array and joint of it (both from 0), or None."""
    names = [name for name, a in arrays.items() for _ in range(len(a))]
    joints = [j for a in arrays.values() for j in range(len(a))]
    bad = ~np.isfinite(np.vstack(list(arrays.values())))
    samples = np.flatnonzero(bad.any(axis=0))
    if not samples.size:
        return None
    row = int(np.argmax(bad[:, samples[0]]))
    return names[row], joints[row], int(samples[0])


def refuse_non_finite(record: Record, source: str, *, then: str = "") -> None:
    """Raise :class:`DataError` naming the first sample and joint at which ``record`` holds a
    NaN or ±inf (a slave that diverged); ``then`` ends the message (what is not done)."""
    found = first_non_finite({"qm": record.qm, "qs": record.qs, "tau": record.tau})
    if found is None:
        return
    name, j, k = found
    value = getattr(record, name)[j, k]
    raise DataError(f"{source}: {name}_{j + 1} (joint {j + 1}) is {value} from sample {k} "
                    f"(t = {k * record.dt:.6g} s): the slave diverged" + (f"; {then}" if then
                                                                          else ""))


def write_csv(record: Record, path: str | Path) -> Path:
    """``t,qm_1..qm_n,qs_1..qs_n,tau_1..tau_n`` with 17 significant digits."""
    n = record.n
    header = (["t"] + [f"qm_{j + 1}" for j in range(n)] + [f"qs_{j + 1}" for j in range(n)]
              + [f"tau_{j + 1}" for j in range(n)])
    t = record.t if record.t is not None else np.arange(record.samples) * record.dt
    data = np.vstack([t, record.qm, record.qs, record.tau]).T
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, data, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    return path


def _from_columns(t, qm, qs, tau, source) -> Record:
    found = first_non_finite({"t": t[None], "qm": qm.T, "qs": qs.T, "tau": tau.T})
    if found is not None:
        name, j, k = found
        column = name if name == "t" else f"{name}_{j + 1} (joint {j + 1})"
        raise DataError(f"{source}: non-finite value in {column} at row {k + 2} (sample {k})")
    if t.size < 3:
        raise DataError(f"{source}: {t.size} samples; a record needs at least 3")
    return Record(dt=uniform_dt(t, source), qm=qm.T.copy(), qs=qs.T.copy(), tau=tau.T.copy(),
                  t=t, source=source)


#: What a CSV record looks like, for the messages that refuse one.
CSV_FORMAT = "a CSV with header t,qm_1..qm_n,qs_1..qs_n,tau_1..tau_n and one row per sample"


def read_csv(path: Path) -> Record:
    """Read a CSV record; every problem is a :class:`DataError` naming the column or row."""
    source = str(path)
    header, rows = read_table(path, f"{CSV_FORMAT}, or an .npz", example="t,qm_1,...")
    # n from whichever quantity the header has, so that what is missing is named in full
    n = max(len({h for h in header if h.startswith(f"{k}_") and not h.startswith("tau_ext")})
            for k in ("qm", "qs", "tau"))
    expected = (["t"] + [f"qm_{j + 1}" for j in range(n)] + [f"qs_{j + 1}" for j in range(n)]
                + [f"tau_{j + 1}" for j in range(n)])
    if n == 0 or sorted(header) != sorted(expected):   # columns are found by name, any order
        wanted = ",".join(expected) if n else "t,qm_1..qm_n,qs_1..qs_n,tau_1..tau_n"
        what = header_problems(header, expected if n else ["t", "qm_1", "qs_1", "tau_1"])
        raise DataError(f"{source}: header must be {wanted}, in any order; got "
                        f"{','.join(header)} ({what}){_force_hint(header)}")
    data = numbers(rows, len(header), source)[:, [header.index(h) for h in expected]]
    return _from_columns(data[:, 0], data[:, 1:1 + n], data[:, 1 + n:1 + 2 * n],
                         data[:, 1 + 2 * n:], source)


def _force_hint(header: list[str]) -> str:
    """A pointer to ``itogen force`` for a record of one arm (q_…, tau_…, no master)."""
    one_arm = any(h.startswith("q_") for h in header) and not any(
        h.startswith(("qm_", "qs_")) for h in header)
    return ("; this looks like one arm's record (t, q_…, tau_…): its external torque is "
            "`itogen force`'s, a master–slave record is `itogen estimate`'s" if one_arm else "")


def read_npz(path: Path) -> Record:
    """Read an NPZ record with arrays t (N), qm, qs, tau (N × n)."""
    source = str(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise DataError(f"{source}: a single array, not an .npz of t, qm, qs, tau")
            missing = [k for k in ("t", "qm", "qs", "tau") if k not in z.files]
            if missing:
                raise DataError(f"{source}: missing arrays {', '.join(missing)} "
                                "(need t, qm, qs, tau)")
            data = {k: np.asarray(z[k], float) for k in ("t", "qm", "qs", "tau")}
    except DataError:
        raise
    except Exception as exc:   # zipfile.BadZipFile, CRC errors, pickled data, …
        raise DataError(f"{source}: not a readable .npz ({type(exc).__name__}: "
                        f"{str(exc).splitlines()[0] if str(exc) else 'corrupt'})") from exc
    t = data["t"].ravel()
    arrays = []
    for k in ("qm", "qs", "tau"):
        a = data[k]
        a = a[:, None] if a.ndim == 1 else a
        if a.ndim != 2 or a.shape[0] != t.size:
            raise DataError(f"{source}: array {k} has shape {a.shape}, expected "
                            f"({t.size}, n)")
        arrays.append(a)
    if len({a.shape[1] for a in arrays}) != 1:
        raise DataError(f"{source}: qm, qs and tau must have the same number of joints")
    return _from_columns(t, *arrays, source)


def read_record(path: str | Path) -> Record:
    """A CSV or NPZ record: an .npz by its extension or its zip signature, else a CSV."""
    path = check_data_path(path, "pass a .csv or .npz record")
    with open(path, "rb") as f:
        zipped = f.read(4) == b"PK\x03\x04"
    return read_npz(path) if path.suffix == ".npz" or zipped else read_csv(path)
