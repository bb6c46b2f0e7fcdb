"""Chapter 5: sensitivity and robustness of the mean-square error: analysis, bounds, the runner,
figure, report section, checks and inventory finders.
"""
