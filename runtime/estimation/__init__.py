"""Chapter 6: master–slave estimation of the PD gains and the environment force: estimator,
accuracy, runner, figures, report section, checks, finders.
"""
