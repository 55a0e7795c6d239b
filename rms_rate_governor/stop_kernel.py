"""
The numerical kernels of ``rigid_stop``, compiled by numba (no Python objects inside).

The reduced chain (base eliminated, zero momentum) is a Lagrangian system whose kinetic energy is
``qdot^T H(q) qdot / 2``: its equations are ``H qddot + c(q, qdot) = f`` with the Christoffel
terms ``c_i = sum_jk (dH_ij/dq_k - dH_jk/dq_i / 2) qdot_j qdot_k``. Around the configuration of the
command, ``H`` is taken to first order in the joint motion of the stop and the Christoffel
symbols at the configuration: that keeps every term of the stop to the order of its travel. The
stop is then integrated with the Coulomb stick-slip logic of :mod:`rigid_stop`, from event to
event, in midpoint steps of at most ``dt_max``.
"""

import math

import numba
import numpy as np

_TOL = 1e-9


@numba.njit(cache=True)
def _solve_spd(a, b):
    """Solve ``a x = b`` for a small symmetric positive definite ``a`` (Cholesky)."""
    n = a.shape[0]
    low = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            if i == j:
                if s <= 0.0:
                    return np.full(n, np.nan)
                low[i, i] = math.sqrt(s)
            else:
                low[i, j] = s / low[j, j]
    y = np.empty(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= low[i, k] * y[k]
        y[i] = s / low[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= low[k, i] * x[k]
        x[i] = s / low[i, i]
    return x


@numba.njit(cache=True)
def reduced_inertia(mass, joints):
    """
    Return ``M_jj - M_jb M_bb^-1 M_bj`` from a floating-base mass matrix (base first, 6 dofs).

    :param mass: the full (symmetric) mass matrix
    :param joints: the velocity indices of the governed joints
    """
    n = joints.shape[0]
    m_bb = mass[:6, :6].copy()
    h = np.empty((n, n))
    coupling = np.empty((6, n))
    for k in range(n):
        coupling[:, k] = _solve_spd(m_bb, mass[:6, joints[k]].copy())
    for i in range(n):
        for k in range(n):
            s = mass[joints[i], joints[k]]
            for b in range(6):
                s -= mass[b, joints[i]] * coupling[b, k]
            h[i, k] = s
    return h


@numba.njit(cache=True)
def local_model(masses, joints, step):
    """
    Return ``H``, its derivatives and the Christoffel symbols from mass matrices.

    :param masses: the mass matrix at the configuration, then at each joint moved by ``step``
        (their upper triangles, as pinocchio's CRBA fills them; overwritten symmetric)
    :param joints: the velocity indices of the governed joints
    :param step: the finite-difference step [rad]
    :returns: ``h`` (n x n), ``dh[k] = dH/dq_k`` and ``gamma[i, j, k]`` with
        ``c_i = sum_jk gamma[i, j, k] qdot_j qdot_k``
    """
    n = joints.shape[0]
    nv = masses.shape[1]
    for m in range(masses.shape[0]):
        for i in range(nv):
            for j in range(i):
                masses[m, i, j] = masses[m, j, i]
    h = reduced_inertia(masses[0], joints)
    dh = np.empty((n, n, n))
    for k in range(n):
        dh[k] = (reduced_inertia(masses[k + 1], joints) - h) / step
    gamma = np.empty((n, n, n))
    for i in range(n):
        for j in range(n):
            for k in range(n):
                gamma[i, j, k] = dh[k, i, j] - 0.5 * dh[i, j, k]
    return h, dh, gamma


@numba.njit(cache=True)
def _slipping_accelerations(h, c, tau, slipping, signs):
    """Return the accelerations with the slipping joints braked and the others held."""
    n = tau.shape[0]
    idx = np.flatnonzero(slipping)
    acc = np.zeros(n)
    m = idx.shape[0]
    if m == 0:
        return acc
    sub = np.empty((m, m))
    rhs = np.empty(m)
    for a in range(m):
        rhs[a] = -tau[idx[a]] * signs[idx[a]] - c[idx[a]]
        for b in range(m):
            sub[a, b] = h[idx[a], idx[b]]
    x = _solve_spd(sub, rhs)
    for a in range(m):
        acc[idx[a]] = x[a]
    return acc


@numba.njit(cache=True)
def _phase(h, c, tau, moving, signs):
    """
    Return the Coulomb-consistent accelerations, slipping set and signs, and whether one exists.

    Moving joints slip against their motion. For the joints at rest every stick/slip choice is
    tried, fewest slipping first: a choice holds when every stuck joint needs no more than its
    brake to stay stuck, and every joint that starts to slip accelerates the way it slips.
    """
    n = tau.shape[0]
    rest = np.flatnonzero(~moving)
    nr = rest.shape[0]
    tol = _TOL * max(np.max(tau), 1.0)
    for count in range(nr + 1):
        for mask in range(1 << nr):
            bits = 0
            for r in range(nr):
                bits += (mask >> r) & 1
            if bits != count:
                continue
            for sign_mask in range(1 << count):
                slipping = moving.copy()
                trial = signs.copy()
                b = 0
                for r in range(nr):
                    if (mask >> r) & 1:
                        slipping[rest[r]] = True
                        trial[rest[r]] = 1.0 if (sign_mask >> b) & 1 == 0 else -1.0
                        b += 1
                acc = _slipping_accelerations(h, c, tau, slipping, trial)
                ok = True
                for i in range(n):
                    if not math.isfinite(acc[i]):
                        ok = False
                        break
                    if slipping[i]:
                        if not moving[i] and acc[i] * trial[i] <= 0.0:
                            ok = False
                            break
                    else:
                        hold = c[i]
                        for k in range(n):
                            hold += h[i, k] * acc[k]
                        if abs(hold) > tau[i] + tol:
                            ok = False
                            break
                if ok:
                    return acc, slipping, trial, True
    return np.zeros(n), moving, signs, False


@numba.njit(cache=True)
def _dynamics(h0, dh, gamma, dq, qdot):
    """Return ``H`` at joint motion ``dq`` (first order) and the Christoffel terms at ``qdot``."""
    n = qdot.shape[0]
    h = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            s = h0[i, j]
            for k in range(n):
                s += dh[k, i, j] * dq[k]
            h[i, j] = s
    c = np.zeros(n)
    for i in range(n):
        s = 0.0
        for j in range(n):
            if qdot[j] == 0.0:
                continue
            t = 0.0
            for k in range(n):
                t += gamma[i, j, k] * qdot[k]
            s += t * qdot[j]
        c[i] = s
    return h, c


@numba.njit(cache=True)
def braked_stop(h0, dh, gamma, jac, tau, qdot0, dt_max, max_steps):
    """
    Integrate the braked stop from joint rates ``qdot0``.

    :param h0: the reduced inertia at the configuration
    :param dh: its derivatives (zeros: constant inertia)
    :param gamma: the Christoffel symbols (zeros: no velocity-product terms)
    :param jac: 6 x n Jacobian of the tool relative to the base (rows v; w)
    :param tau: brake slip torques
    :param qdot0: initial joint rates
    :param dt_max: longest step; with constant inertia and no velocity-product terms the
        accelerations are constant between events and any step is exact
    :param max_steps: steps before giving up
    :returns: (distance, angle, time, events, stopped, final joint motion)
    """
    n = tau.shape[0]
    qdot = qdot0.copy()
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(qdot[i]))
    if scale == 0.0:
        return 0.0, 0.0, 0.0, 0, True, np.zeros(n)
    eps = 1e-12 * scale
    slipping = np.abs(qdot) > eps
    signs = np.sign(qdot)
    dq = np.zeros(n)
    nonlinear = np.any(dh != 0.0) or np.any(gamma != 0.0)
    t = 0.0
    distance = 0.0
    angle = 0.0
    events = 0
    for _ in range(max_steps):
        h, c = _dynamics(h0, dh, gamma, dq, qdot)
        acc, slipping, signs, ok = _phase(h, c, tau, slipping, signs)
        if not ok:
            return distance, angle, t, events, False, dq
        if not np.any(slipping):
            return distance, angle, t, events, True, dq
        dt, k = _next_event(qdot, acc, slipping, signs, dt_max)
        if nonlinear:
            # midpoint: the accelerations at the middle of the step, same stick-slip set
            half = 0.5 * dt
            h, c = _dynamics(h0, dh, gamma,
                             dq + qdot * half + (0.5 * half * half) * acc,
                             qdot + acc * half)
            acc = _slipping_accelerations(h, c, tau, slipping, signs)
            dt, k = _next_event(qdot, acc, slipping, signs, dt_max)
        if not math.isfinite(dt):
            return distance, angle, t, events, False, dq
        # the largest excursion: at the middle or the end of the step
        for frac in (0.5, 1.0):
            step = frac * dt
            moved = dq + qdot * step + (0.5 * step * step) * acc
            motion = np.zeros(6)
            for r in range(6):
                for i in range(n):
                    motion[r] += jac[r, i] * moved[i]
            distance = max(distance, math.sqrt(motion[0] ** 2 + motion[1] ** 2 + motion[2] ** 2))
            angle = max(angle, math.sqrt(motion[3] ** 2 + motion[4] ** 2 + motion[5] ** 2))
        dq = dq + qdot * dt + (0.5 * dt * dt) * acc
        qdot = qdot + acc * dt
        t += dt
        if k >= 0:
            qdot[k] = 0.0
            slipping[k] = False
            events += 1
        for i in range(n):
            # joints that reached zero at the same time, or overshot it, stop too
            if slipping[i] and (abs(qdot[i]) <= eps or qdot[i] * signs[i] < 0.0):
                qdot[i] = 0.0
                slipping[i] = False
                events += 1
    return distance, angle, t, events, False, dq


@numba.njit(cache=True)
def _next_event(qdot, acc, slipping, signs, dt_max):
    """Return the step to the next slipping joint's zero rate (or ``dt_max``) and that joint."""
    best = math.inf
    k = -1
    for i in range(qdot.shape[0]):
        if slipping[i] and acc[i] * signs[i] < 0.0:
            t = -qdot[i] / acc[i]
            if t < best:
                best = t
                k = i
    if best > dt_max:
        return dt_max, -1
    return best, k
