"""Chapter 4: the closed loop (simulation), velocity signals, the C example, the numpy reference,
their figures, report section, checks and inventory finders.
"""
