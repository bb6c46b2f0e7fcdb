"""Symbolic side of itogen: the math, written once in CasADi SX, in layers that import only the
layers below them — dynamics, stochastic, control, sensitivity, estimation, force — and
codegen on top, which writes what runtime loads. The modules here are below every layer:
:mod:`.kernels` (call-node Functions and their ports), :mod:`.entries` (what a layer hands the
code generator), :mod:`.messages` (errors that name parameters) and :mod:`.progress`.

Nothing here runs numerics loops; ``runtime`` loads what ``symbolic.codegen`` writes.
"""
