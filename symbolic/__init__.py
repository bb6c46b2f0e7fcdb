"""Symbolic side of itogen: robot models and derivations, written once in CasADi SX.

Nothing here runs numerics loops; ``runtime`` loads what ``symbolic.codegen`` writes.
"""
