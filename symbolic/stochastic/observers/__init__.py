"""State observers, one module each: the continuous–discrete EKF (:mod:`.cd_ekf`), the thesis's
Kalman–Bucy form (:mod:`.kalman_bucy`) and the workbook's low-pass differentiator
(:mod:`.lowpass`), over the pieces they share (:mod:`.common`).

Every observer is split into ``correct`` (at the sample t_k, with the measurement z_k) and
``propagate`` (from t_k to t_{k+1} with the torque τ_k held), so that the control step can use
the corrected estimate at t_k. All Jacobians are exact (CasADi). A non-finite measurement is
ignored (prediction only) and reported in the status flag. How each plugs into a control loop
(its :class:`~symbolic.control.loop_specs.ObserverSpec`) is :mod:`symbolic.control.observer_specs`.
"""
