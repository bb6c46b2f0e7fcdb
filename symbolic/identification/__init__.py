"""Identifying a robot's inertial and friction parameters from its own record: the base
parameters of the joint-torque regressor (:mod:`.base_parameters`), named as combinations of the
standard ones, with the null space kept at the URDF's values."""
