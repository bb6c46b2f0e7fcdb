"""A ROS 2 bag (sqlite3 or MCAP) of ``sensor_msgs/JointState`` as a force record: positions and
efforts matched to the robot's joints by name, on a uniform time grid. Read with ``rosbags``
(pure Python, no ROS install; ``pip install 'itogen[ros]'``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from itogen.runtime.core.csv_table import DataError, increasing_steps
from itogen.runtime.force.record import ForceRecord

JOINT_STATE = "sensor_msgs/msg/JointState"
#: A bag's sample times may jitter by this fraction of a step; beyond, it is resampled onto a
#: uniform grid by linear interpolation (and a gap over 2.5 steps is refused).
JITTER = 1e-6


def is_bag(path: Path) -> bool:
    """A rosbag2 folder (metadata.yaml beside its storage) or a lone .db3 / .mcap file."""
    return (path.is_dir() and (path / "metadata.yaml").is_file()) or path.suffix in (".db3",
                                                                                    ".mcap")


def read_joint_state_bag(path: str | Path, joints: list[str], *, topic: str | None = None
                         ) -> tuple[ForceRecord, dict]:
    """The record of the bag's JointState topic (``topic``, or the only one, or
    ``/joint_states``) for the joints ``joints`` (q's order), and what was done to it."""
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise DataError(f"{path}: reading a ROS 2 bag needs the rosbags package: "
                        "python -m pip install 'itogen[ros]'") from None
    path, source = Path(path), str(path)
    try:
        with AnyReader([path]) as reader:
            conns = [c for c in reader.connections if c.msgtype == JOINT_STATE]
            topics = sorted({c.topic for c in conns})
            chosen = _topic(source, topics, topic, sorted({c.topic for c in reader.connections}))
            stamps, q, effort = [], [], []
            for conn, _, raw in reader.messages(connections=[c for c in conns
                                                             if c.topic == chosen]):
                msg = reader.deserialize(raw, conn.msgtype)
                index = {name: k for k, name in enumerate(msg.name)}
                missing = [j for j in joints if j not in index]
                if missing:
                    raise DataError(f"{source}: {chosen} has no joint {', '.join(missing)} "
                                    f"(its joints: {', '.join(msg.name)})")
                if len(msg.effort) != len(msg.name):
                    raise DataError(f"{source}: {chosen} messages carry no effort for every "
                                    "joint; the record needs the commanded torques")
                cols = [index[j] for j in joints]
                stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
                q.append(np.asarray(msg.position, float)[cols])
                effort.append(np.asarray(msg.effort, float)[cols])
    except DataError:
        raise
    except Exception as exc:     # a folder that is not a bag, a damaged file
        raise DataError(f"{source}: not a readable ROS 2 bag ({type(exc).__name__}: "
                        f"{str(exc).splitlines()[0] if str(exc) else 'unreadable'})") from exc
    if len(stamps) < 3:
        raise DataError(f"{source}: {len(stamps)} JointState messages on {chosen}; a record "
                        "needs at least 3")
    return _uniform(np.array(stamps), np.array(q), np.array(effort), source, chosen)


def _topic(source, topics, wanted, every):
    if wanted is not None:
        if wanted not in topics:
            raise DataError(f"{source}: no JointState topic {wanted!r} (JointState topics: "
                            f"{', '.join(topics) or 'none'})")
        return wanted
    if not topics:
        raise DataError(f"{source}: no sensor_msgs/JointState topic (topics: "
                        f"{', '.join(every) or 'none'})")
    if len(topics) == 1:
        return topics[0]
    if "/joint_states" in topics:
        return "/joint_states"
    raise DataError(f"{source}: several JointState topics ({', '.join(topics)}); name one")


def _uniform(t, q, effort, source, topic):
    """The samples on a uniform grid: as recorded when the stamps are uniform, else linearly
    interpolated onto t₀ + kΔ, Δ the mean step; refused if time goes back or has a gap (over
    2.5 median steps)."""
    steps, dt = increasing_steps(t, source, lambda k: f"{topic}'s message {k + 1}")
    if steps.max() > 2.5 * dt:
        k = int(np.argmax(steps))
        raise DataError(f"{source}: {topic} has a gap of {steps[k]:.3g} s after t = "
                        f"{t[k] - t[0]:.6g} s (its step is {dt:.3g} s)")
    info = {"topic": topic, "messages": int(t.size), "resampled": False}
    if np.all(np.abs(steps - dt) <= JITTER * dt):
        return ForceRecord(t=t - t[0], q=q, tau=effort, dt=dt), info
    dt = float((t[-1] - t[0]) / (t.size - 1))         # the mean step: a jittered clock's rate
    grid = t[0] + dt * np.arange(t.size)
    def resample(a):
        return np.column_stack([np.interp(grid, t, a[:, j]) for j in range(a.shape[1])])
    info.update(resampled=True, max_jitter_s=float(np.abs(steps - dt).max()))
    return ForceRecord(t=grid - t[0], q=resample(q), tau=resample(effort), dt=dt), info
