"""Compiled plant (motors, RK4, ground contact, exogenous inputs) and the fused lockstep loop.

The plain-Python plant (``sitl.plant``, ``sitl.dynamics``, ``sitl.motors``) is the reference;
the kernels here repeat it operation for operation on float64 arrays (numba, no fastmath).
"""
