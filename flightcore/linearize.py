"""Hover linearisation of the nonlinear model in NED/FRD (the paper's eq. 7, 13, 14 corrected).

The paper's eq. (7) reads x'' = theta g, y'' = -phi g, z'' = -g + U1/m. Its own nonlinear model
(eq. 1: z'' = g - cos(phi)cos(theta) U1/m, z down) linearised at hover instead gives

    x'' = -g theta,   y'' = +g phi,   z'' = g - U1/m   (so dz'' = -dU1/m),

which is what we use: a NED frame with z down, FRD body, ZYX Euler angles. Linear airframe drag
(when the parameter set has it) adds -c/m on the velocity diagonal, yaw damping -gamma/I_z on r.
"""

from __future__ import annotations

import numpy as np

from flightcore.params import VehicleParams

# Indices in the paper's state order (eq. 2): x, x', y, y', z, z', phi, p, theta, q, psi, r.
X, VX, Y, VY, Z, VZ, ROLL, P, PITCH, Q, YAW, R = range(12)


def hover_model(params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Continuous linear model at hover, dx = A dx + B du.

    Returns
    -------
    A : ndarray, shape (12, 12)
        State matrix in the order of eq. (2) (rates are FRD body rates, equal to Euler rates at
        hover).
    B : ndarray, shape (12, 4)
        Input matrix for du = (dU1 [N], tau_roll [N m], tau_pitch [N m], tau_yaw [N m]).
    """
    g, m, c = params.gravity_m_s2, params.mass_kg, params.linear_drag_n_s_m
    A = np.zeros((12, 12))
    B = np.zeros((12, 4))
    for pos, vel in ((X, VX), (Y, VY), (Z, VZ), (ROLL, P), (PITCH, Q), (YAW, R)):
        A[pos, vel] = 1.0
    for vel in (VX, VY, VZ):
        A[vel, vel] = -c / m
    A[R, R] = -params.yaw_damping_nm_s_rad / params.izz_kg_m2
    A[VX, PITCH] = -g
    A[VY, ROLL] = g
    B[VZ, 0] = -1.0 / m
    B[P, 1] = 1.0 / params.ixx_kg_m2
    B[Q, 2] = 1.0 / params.iyy_kg_m2
    B[R, 3] = 1.0 / params.izz_kg_m2
    return A, B


def axis_model(gain: float) -> tuple[np.ndarray, np.ndarray]:
    """Double integrator [e, e'] with input gain ``gain``: eq. (13) (gain 1) and eq. (14).

    In our frames eq. (14) is x'' = -g theta (gain -g) and y'' = +g phi (gain +g); the paper's
    eq. (13) is z'' = u_z (gain 1, u_z = g - U1/m).
    """
    return np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [gain]])


def integral_axis_model() -> tuple[np.ndarray, np.ndarray]:
    """Triple integrator [int e, e, e'] with acceleration input, for LQI design."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    return A, np.array([[0.0], [0.0], [1.0]])
