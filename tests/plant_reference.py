"""An independent reference of the plant, sharing no code with the FMU.

Where the FMU types out docs/MODEL.md's closed forms, this module derives the same physics from
first principles, so that a slip in either shows up as a disagreement:

* the inertia matrix from the velocity Jacobians of the point masses,
  ``M = sum m Jv^T Jv + I Jw^T Jw``;
* Coriolis/centripetal torques from the Christoffel symbols of ``M``, with ``dM/dq`` by
  complex-step differentiation (exact to rounding);
* gravity as the gradient of the potential energy (complex step again);
* the interaction torque ``T_HM = J^T K_f (p_H - p_M)`` with ``J`` the complex-step
  Jacobian of the end pose (not the typed-out Eq. 7);
* the armature equation ``LA di/dt = U - RA i - Ke dq``, ``T_L = Kt i``; with safe torque off
  the terminal voltage is the braking resistor's, ``U = -R_brake i``;
* the joint stops as contact forces of the penetration beyond each end of the range, spring
  plus damper, a contact only pushing (``numpy.clip`` of the contact law at zero).

Integration: scipy ``solve_ivp`` (DOP853) per communication step, ``U`` held and ``q_H``
moving linearly with ``dq_H`` over the step, as the FMU is specified to do.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

DEFAULTS = dict(l1=0.30, l2=0.28, m1=2.0, m2=1.5, lc1=0.15, lc2=0.14, I1=0.015, I2=0.0098,
                g=9.81, m_load=0.0, Kt=6.0, Ke=6.0, RA=1.0, LA=1.0e-3, Jr=0.0, b=0.0,
                Kf_x=4000.0, Kf_y=8000.0, Kf_z=500.0,
                q1_min=-1.75, q1_max=3.0, q2_min=-0.5, q2_max=2.6, K_stop=2.0e5, D_stop=100.0,
                R_brake=0.0)

EPS = 1e-30   # complex-step size


def _points(p, q):
    """Positions of link 1's COM, link 2's COM and the load (x right, y up; q from down)."""
    q1, q2 = q
    elbow = np.array([p["l1"] * np.sin(q1), -p["l1"] * np.cos(q1)])
    com1 = np.array([p["lc1"] * np.sin(q1), -p["lc1"] * np.cos(q1)])
    com2 = elbow + np.array([p["lc2"] * np.sin(q1 + q2), -p["lc2"] * np.cos(q1 + q2)])
    load = elbow + np.array([p["l2"] * np.sin(q1 + q2), -p["l2"] * np.cos(q1 + q2)])
    return com1, com2, load


def pose(p, q):
    """End pose (x, y, orientation) of the chain."""
    _, _, load = _points(p, q)
    return np.array([load[0], load[1], q[0] + q[1]])


def _cjac(fun, q):
    """Complex-step Jacobian of ``fun`` at ``q`` (columns = dq1, dq2)."""
    cols = []
    for k in range(2):
        dq = np.zeros(2, dtype=complex)
        dq[k] = 1j * EPS
        cols.append(np.imag(fun(np.asarray(q, dtype=complex) + dq)) / EPS)
    return np.stack(cols, axis=-1)


def mass_matrix(p, q):
    q = np.asarray(q)
    M = np.zeros((2, 2), dtype=q.dtype if np.iscomplexobj(q) else float)
    # translational part from the velocity Jacobian of each point mass; written with numpy
    # functions only, so that M stays complex-analytic in q for the complex step of dM/dq
    for k, m in enumerate((p["m1"], p["m2"], p["m_load"])):
        Jv = _point_jacobian(p, q, k)
        M = M + m * (Jv.T @ Jv)
    Jw1 = np.array([[1.0, 0.0]])
    Jw2 = np.array([[1.0, 1.0]])
    M = M + p["I1"] * (Jw1.T @ Jw1) + p["I2"] * (Jw2.T @ Jw2)
    M = M + p["Jr"] * np.eye(2)
    return M


def _point_jacobian(p, q, k):
    """d(point k)/dq of link 1's COM (k=0), link 2's COM (k=1) or the load (k=2)."""
    q1, q2 = q
    a1 = q1
    a12 = q1 + q2
    if k == 0:
        r = p["lc1"]
        return np.array([[r * np.cos(a1), 0.0 * q2], [r * np.sin(a1), 0.0 * q2]])
    r2 = p["lc2"] if k == 1 else p["l2"]
    return np.array([[p["l1"] * np.cos(a1) + r2 * np.cos(a12), r2 * np.cos(a12)],
                     [p["l1"] * np.sin(a1) + r2 * np.sin(a12), r2 * np.sin(a12)]])


def potential(p, q):
    com1, com2, load = _points(p, q)
    return p["g"] * (p["m1"] * com1[1] + p["m2"] * com2[1] + p["m_load"] * load[1])


def stop_torques(p, q, dq):
    """Generalised forces of the joint stops: each end of the range pushes the joint back with
    ``K * penetration + D * penetration rate`` while that is positive, and not at all outside
    contact."""
    q, dq = np.asarray(q, dtype=float), np.asarray(dq, dtype=float)
    lo = np.array([p["q1_min"], p["q2_min"]])
    hi = np.array([p["q1_max"], p["q2_max"]])
    below, above = q < lo, q > hi
    push_up = np.clip(p["K_stop"] * (lo - q) + p["D_stop"] * (-dq), 0.0, None)
    push_down = np.clip(p["K_stop"] * (q - hi) + p["D_stop"] * dq, 0.0, None)
    return np.where(below, push_up, 0.0) - np.where(above, push_down, 0.0)


def rhs(p, x, U, qH, STO=(0.0, 0.0)):
    q = np.array(x[:2], dtype=float)
    dq = np.array(x[2:4], dtype=float)
    i = np.array(x[4:6], dtype=float)
    M = mass_matrix(p, q)
    # dM/dq_k by complex step: dM[k] = dM/dq_k
    dM = []
    for k in range(2):
        dqk = np.zeros(2, dtype=complex)
        dqk[k] = 1j * EPS
        dM.append(np.imag(mass_matrix(p, q + dqk)) / EPS)
    # Christoffel: c_i = sum_jk 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) dq_j dq_k
    c = np.zeros(2)
    for a in range(2):
        for j in range(2):
            for k in range(2):
                c[a] += 0.5 * (dM[k][a, j] + dM[j][a, k] - dM[a][j, k]) * dq[j] * dq[k]
    G = np.array([np.imag(potential(p, q + np.array([1j * EPS, 0]))) / EPS,
                  np.imag(potential(p, q + np.array([0, 1j * EPS]))) / EPS])
    J = _cjac(lambda qq: pose(p, qq), q)
    K = np.diag([p["Kf_x"], p["Kf_y"], p["Kf_z"]])
    T_HM = J.T @ (K @ (pose(p, np.asarray(qH, dtype=float)) - pose(p, q)))
    T_L = p["Kt"] * i
    ddq = np.linalg.solve(M, T_L + T_HM - c - G - p["b"] * dq + stop_torques(p, q, dq))
    off = np.asarray(STO, dtype=float) >= 0.5
    terminal = np.where(off, -p["R_brake"] * i, np.asarray(U, dtype=float))
    di = (terminal - p["RA"] * i - p["Ke"] * dq) / p["LA"]
    return np.concatenate([dq, ddq, di])


def interaction_torque(p, qM, qH):
    J = _cjac(lambda qq: pose(p, qq), np.asarray(qM, dtype=float))
    K = np.diag([p["Kf_x"], p["Kf_y"], p["Kf_z"]])
    return J.T @ (K @ (pose(p, np.asarray(qH, dtype=float)) - pose(p, np.asarray(qM, dtype=float))))


def simulate(p, x0, U, qH, dqH, h, rtol=1e-10, atol=1e-12, STO=None):
    """States at every communication point: ``U[k]`` (and ``STO[k]``) held, ``q_H`` linear
    over step k."""
    x = np.asarray(x0, dtype=float)
    out = [x]
    for k in range(len(U)):
        a, d = np.asarray(qH[k]), np.asarray(dqH[k])
        sto = (0.0, 0.0) if STO is None else STO[k]
        sol = solve_ivp(lambda s, y: rhs(p, y, U[k], a + d * s, sto), (0.0, h), x,
                        method="DOP853", rtol=rtol, atol=atol)
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def seed_motion(n, h, A=np.pi / 3, f=1.0 / 3.0):
    """Paper Eq. 9 sampled at t_k = k h, with exact derivatives (right-hand at the kinks)."""
    t = np.arange(n) * h
    w = 2 * np.pi * f
    s, c = np.sin(w * t), np.cos(w * t)
    qH = np.stack([A * s, A * np.abs(s)], axis=1)
    u = 2 * f * t                                   # kinks of |sin| where u is whole
    kink = np.abs(u - np.round(u)) <= 1e-9 * np.maximum(1.0, np.abs(u))
    sign = np.where(kink, np.sign(c), np.where(s > 0, 1.0, -1.0))
    dqH = np.stack([A * w * c, A * w * c * sign], axis=1)
    return t, qH, dqH
