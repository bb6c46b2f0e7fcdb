"""A user's own model for itogen: a double pendulum of point masses with joint friction.

Use it wherever a model name is accepted:
    itogen derive --model-file examples/double_pendulum_with_friction.py
    itogen generate --model-file examples/double_pendulum_with_friction.py --out my_generated
"""

from itogen.symbolic.dynamics.lagrangian import RobotModel


def kinetic(m, q, qdot, theta):
    """T [J] of two point masses on massless rods; q measured from the downward vertical."""
    l1, l2, m1, m2 = theta[:4]
    v1_sq = (l1 * qdot[0]) ** 2
    v2_sq = (l1 * qdot[0]) ** 2 + (l2 * (qdot[0] + qdot[1])) ** 2 \
        + 2 * l1 * l2 * qdot[0] * (qdot[0] + qdot[1]) * m.cos(q[1])
    return 0.5 * m1 * v1_sq + 0.5 * m2 * v2_sq


def potential(m, q, theta):
    l1, l2, m1, m2, g = theta[:5]
    return -(m1 + m2) * g * l1 * m.cos(q[0]) - m2 * g * l2 * m.cos(q[0] + q[1])


def friction(m, q, qdot, theta):
    return [theta[5] * qdot[0], theta[6] * qdot[1]]


def build() -> RobotModel:
    return RobotModel(
        name="double_pendulum",
        n=2,
        param_names=["l1", "l2", "m1", "m2", "g", "d1", "d2"],
        param_nominal=[0.3, 0.25, 0.5, 0.4, 9.81, 0.01, 0.01],
        param_halfwidth=[0.0, 0.0, 0.05, 0.05, 0.0, 0.005, 0.005],
        kinetic=kinetic,
        potential=potential,
        friction=friction,
        description="double pendulum of point masses with viscous joint friction",
    )
