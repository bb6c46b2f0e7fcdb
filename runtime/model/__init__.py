"""The robot model and its generated code, checked: derivation against the thesis, sympy, closed
forms, finite differences and Pinocchio; URDF robots.
"""
