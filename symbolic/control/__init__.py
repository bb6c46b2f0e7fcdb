"""Chapter 4: the feedback gain laws (3.30 and its Lyapunov variant), computed torque (3.32), one
control step assembled from an observer and a law, the closed loop, and the registry of the
observers and laws the loops are built from."""
