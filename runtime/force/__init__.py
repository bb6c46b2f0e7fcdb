"""``itogen force``: the external joint torque of one arm from its encoders and commanded
torques — the force EKF online, the smoother offline, the momentum observers beside them."""
