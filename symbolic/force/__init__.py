"""The environment force: the EKF over [q; q̇; τ_ext], the momentum observer that is its
yardstick, and the contact scenario's plant whose external torque is known."""
