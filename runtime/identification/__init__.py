"""``itogen identify`` and ``itogen excite``: a robot's inertial and friction parameters from its
own record, and the trajectory that excites them."""
