"""The robot's dynamics, written once: spatial algebra, the Euler–Lagrange derivation
(eq. 4.1), the robot models (the Phantom Omni, planar arms, any URDF's), their M(q) and
N(q, q̇), the joint-torque regressor Y, a link's kinematics, and the factorisations every layer
above solves with."""
