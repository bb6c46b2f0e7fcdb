"""The stochastic robot model (thesis §3.2): the drift psi, its exact Jacobian psi_jac, the noise
map G, the stiff-stable steps, and the state observers (:mod:`.observers`)."""
