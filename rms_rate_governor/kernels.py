"""
The per-command arithmetic of the governor, compiled by numba.

Every command runs the Jacobian's damped pseudo-inverse and the paper's estimator on 6-vectors
and 6 x N matrices. In numpy each small operation costs a microsecond or more of call overhead,
and each Python step between them more when the process wakes up for a command with its caches
cold. Here each piece is one call, and :func:`paper_step` chains them all: from pinocchio's frame
data to the governed command. :mod:`rate_limit` keeps the readable numpy version of the
formulas and ``Governor._step`` the readable chain; the tests hold each pair equal.
"""

import math

import numba
import numpy as np

_SWEEPS = 30


@numba.njit(cache=True)
def svd_jacobi(a):
    """
    Return ``u, s, v`` with ``a = u diag(s) v^T`` (one-sided Jacobi, for small matrices).

    :param a: m x n with m >= n or m < n (it works on the columns of ``a``; for m < n the
        extra singular values are zero)
    """
    m, n = a.shape
    w = a.copy()
    v = np.eye(n)
    for _ in range(_SWEEPS):
        off = 0.0
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for i in range(m):
                    alpha += w[i, p] * w[i, p]
                    beta += w[i, q] * w[i, q]
                    gamma += w[i, p] * w[i, q]
                scale = math.sqrt(alpha) * math.sqrt(beta)
                if scale == 0.0 or abs(gamma) <= 1e-15 * scale:
                    continue
                off = max(off, abs(gamma) / scale)
                zeta = (beta - alpha) / (2.0 * gamma)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(m):
                    x, y = w[i, p], w[i, q]
                    w[i, p] = c * x - s * y
                    w[i, q] = s * x + c * y
                for i in range(n):
                    x, y = v[i, p], v[i, q]
                    v[i, p] = c * x - s * y
                    v[i, q] = s * x + c * y
        if off <= 1e-15:
            break
    sing = np.empty(n)
    u = np.zeros((m, n))
    for k in range(n):
        norm = 0.0
        for i in range(m):
            norm += w[i, k] * w[i, k]
        norm = math.sqrt(norm)
        sing[k] = norm
        if norm > 0.0:
            for i in range(m):
                u[i, k] = w[i, k] / norm
    return u, sing, v


@numba.njit(cache=True)
def damped_pinv(jac, damping):
    """Return ``V diag(s / (s^2 + damping^2)) U^T`` of ``jac`` (n x m for an m x n ``jac``)."""
    m, n = jac.shape
    u, s, v = svd_jacobi(jac)
    out = np.zeros((n, m))
    for k in range(n):
        if s[k] == 0.0:
            continue
        f = s[k] / (s[k] * s[k] + damping * damping)
        for i in range(n):
            vik = v[i, k] * f
            for j in range(m):
                out[i, j] += vik * u[j, k]
    return out


@numba.njit(cache=True)
def relative_kinematics(j_tool, j_base, p_tool, p_base, r_base, r_tool, r_cmd):
    """
    Return the relative Jacobian and the frame quantities of :class:`model.ArmState`.

    The relative velocity of the tool origin seen from the base is
    ``v_t - v_b - w_b x (p_t - p_b)`` and the relative angular velocity ``w_t - w_b`` (world
    axes); both are then expressed in the command frame's axes.

    :param j_tool: tool frame's world-aligned Jacobian (rows v; w)
    :param j_base: base frame's world-aligned Jacobian
    :param p_tool: tool origin, world
    :param p_base: base origin, world
    :param r_base: rotations of the base, tool and command frames in the world
    :returns: ``jacobian`` (6 x N, command axes), ``tip_in_base``, ``rot_base_command``,
        ``rot_tool_command``
    """
    n = j_tool.shape[1]
    lever = p_tool - p_base
    rel = j_tool - j_base
    for k in range(n):
        # - w_b x lever = lever x w_b
        wx, wy, wz = j_base[3, k], j_base[4, k], j_base[5, k]
        rel[0, k] += lever[1] * wz - lever[2] * wy
        rel[1, k] += lever[2] * wx - lever[0] * wz
        rel[2, k] += lever[0] * wy - lever[1] * wx
    jac = np.empty((6, n))
    for k in range(n):
        for r in range(3):
            jac[r, k] = r_cmd[0, r] * rel[0, k] + r_cmd[1, r] * rel[1, k] + \
                r_cmd[2, r] * rel[2, k]
            jac[3 + r, k] = r_cmd[0, r] * rel[3, k] + r_cmd[1, r] * rel[4, k] + \
                r_cmd[2, r] * rel[5, k]
    tip = np.zeros(3)
    base_cmd = np.zeros((3, 3))
    tool_cmd = np.zeros((3, 3))
    for r in range(3):
        for k in range(3):
            tip[r] += r_base[k, r] * lever[k]
            for c in range(3):
                base_cmd[r, c] += r_base[k, r] * r_cmd[k, c]
                tool_cmd[r, c] += r_tool[k, r] * r_cmd[k, c]
    return jac, tip, base_cmd, tool_cmd


@numba.njit(cache=True)
def _inertia_about(mass, com, inertia, point, axis):
    r0, r1, r2 = com[0] - point[0], com[1] - point[1], com[2] - point[2]
    ra = r0 * axis[0] + r1 * axis[1] + r2 * axis[2]
    aia = 0.0
    for i in range(3):
        for j in range(3):
            aia += axis[i] * inertia[i, j] * axis[j]
    return aia + mass * (r0 * r0 + r1 * r1 + r2 * r2 - ra * ra)


@numba.njit(cache=True)
def _ramp_speed(load, limit, m1, m2):
    """Return the paper's ``V_max`` and ``t_end`` (0 and nan when the load does not resist)."""
    if not (math.isfinite(load) and load > 0.0):
        return 0.0, math.nan
    t_end = math.sqrt(3.0 * limit * m1 * m2 / ((m1 + m2) * load))
    return 0.5 * load * t_end * (1.0 / m1 + 1.0 / m2), t_end


@numba.njit(cache=True)
def paper_estimate(jac, jinv, xi, torques, base_mass, base_com, base_inertia, payload_mass,
                   payload_com, payload_inertia, rot_base_command, rot_tool_command,
                   tip_in_base, stop_distance, stop_angle, sign_zero, joint_rate_limits):
    """
    Run the paper's estimator (see :func:`rate_limit.estimate`) in one call.

    :param joint_rate_limits: per joint [rad/s]
    :returns: ``qdot, residual, brake, wrench, scalars`` with ``scalars`` = [f_max, t_max,
        inertia_base, inertia_payload, t_end_linear, t_end_angular, v_max, w_max, sum of
        |qdot| (non-finite when a rate is), |v|, |w|, the largest scale that no joint-rate
        limit forbids (inf when no joint moves)]
    """
    n = jac.shape[1]
    qdot = np.zeros(n)
    for i in range(n):
        for j in range(6):
            qdot[i] += jinv[i, j] * xi[j]
    norm = 0.0
    res = 0.0
    for r in range(6):
        x = -xi[r]
        for i in range(n):
            x += jac[r, i] * qdot[i]
        res += x * x
        norm += xi[r] * xi[r]
    residual = math.sqrt(res) / math.sqrt(norm)
    top = 0.0
    for i in range(n):
        top = max(top, abs(qdot[i]))
    brake = np.zeros(n)
    for i in range(n):
        if abs(qdot[i]) > sign_zero * top:
            brake[i] = -torques[i] if qdot[i] > 0.0 else torques[i]
    wrench = np.zeros(6)
    for r in range(6):
        for i in range(n):
            wrench[r] += jinv[i, r] * brake[i]
    scalars = np.full(12, np.nan)
    v_norm = math.sqrt(xi[0] ** 2 + xi[1] ** 2 + xi[2] ** 2)
    w_norm = math.sqrt(xi[3] ** 2 + xi[4] ** 2 + xi[5] ** 2)
    total = 0.0
    rate_bound = math.inf
    for i in range(n):
        rate = abs(qdot[i])
        total += rate
        if rate > 0.0:
            rate_bound = min(rate_bound, joint_rate_limits[i] / rate)
    scalars[8] = total
    scalars[9] = v_norm
    scalars[10] = w_norm
    scalars[11] = rate_bound
    if v_norm > 0.0:
        f_max = -(wrench[0] * xi[0] + wrench[1] * xi[1] + wrench[2] * xi[2]) / v_norm
        v_max, t_lin = _ramp_speed(f_max, stop_distance, base_mass, payload_mass)
        scalars[0] = f_max
        scalars[6] = v_max
        if v_max > 0.0:
            scalars[4] = t_lin
    if w_norm > 0.0:
        w_hat = xi[3:] / w_norm
        t_max = -(wrench[3] * w_hat[0] + wrench[4] * w_hat[1] + wrench[5] * w_hat[2])
        axis_base = np.zeros(3)
        axis_tool = np.zeros(3)
        for r in range(3):
            for k in range(3):
                axis_base[r] += rot_base_command[r, k] * w_hat[k]
                axis_tool[r] += rot_tool_command[r, k] * w_hat[k]
        i_base = _inertia_about(base_mass, base_com, base_inertia, tip_in_base, axis_base)
        i_payload = _inertia_about(payload_mass, payload_com, payload_inertia, np.zeros(3),
                                   axis_tool)
        scalars[1] = t_max
        scalars[2] = i_base
        scalars[3] = i_payload
        if i_base > 0.0 and i_payload > 0.0:
            w_max, t_ang = _ramp_speed(t_max, stop_angle, i_base, i_payload)
            scalars[7] = w_max
            if w_max > 0.0:
                scalars[5] = t_ang
        else:
            scalars[7] = 0.0
    return qdot, residual, brake, wrench, scalars


@numba.njit(cache=True)
def _norm(x, start):
    return math.sqrt(x[start] ** 2 + x[start + 1] ** 2 + x[start + 2] ** 2)


@numba.njit(cache=True)
def stick_intent(cmd, linear_full_scale, angular_full_scale, max_linear, max_angular):
    """Return the deflections clipped to [-1, 1] and the twist they ask for at the caps."""
    stick = np.empty(6)
    intent = np.empty(6)
    for r in range(6):
        if r < 3:
            full, top = linear_full_scale, max_linear
        else:
            full, top = angular_full_scale, max_angular
        u = min(1.0, max(-1.0, cmd[r] / full))
        stick[r] = u
        intent[r] = u * top
    return stick, intent


# the modes, as mode_candidate takes them
PROPORTIONAL, FULL_DEFLECTION = 0, 1


@numba.njit(cache=True)
def mode_candidate(stick, fastest, mode, threshold, nominal_linear, nominal_angular):
    """
    Return the mode's output before the final check, what it asked for, and the full parts.

    The last is a bit set of the parts at full deflection (bit 0 linear, bit 1 angular); see
    ``Governor._mode_candidate``.
    """
    candidate = np.zeros(6)
    asked = np.zeros(6)
    full = 0
    for part in range(2):
        o = 3 * part
        size = _norm(stick, o)
        if size == 0.0:
            continue
        top = _norm(fastest, o)
        deflection = max(abs(stick[o]), abs(stick[o + 1]), abs(stick[o + 2]))
        nominal = nominal_linear if part == 0 else nominal_angular
        for r in range(o, o + 3):
            u = stick[r]
            if mode == PROPORTIONAL:
                candidate[r] = u * (deflection * top / size)
                asked[r] = candidate[r]
            elif deflection >= threshold:
                candidate[r] = u * (top / size)
                asked[r] = candidate[r]
            else:
                asked[r] = u * nominal
                candidate[r] = u * nominal
        if mode == FULL_DEFLECTION:
            if deflection >= threshold:
                full |= 1 << part
            elif size * nominal > top:
                for r in range(o, o + 3):
                    candidate[r] = stick[r] * (top / size)
    return candidate, asked, full


@numba.njit(cache=True)
def finish(candidate, request, scale, unlimited):
    """Return the output, the fastest allowed twist, output / request and whether limited."""
    out = np.empty(6)
    max_safe = np.empty(6)
    req = 0.0
    got = 0.0
    limited = False
    for r in range(6):
        out[r] = candidate[r] * min(1.0, scale)
        max_safe[r] = candidate[r] * scale
        req += request[r] * request[r]
        got += out[r] * out[r]
        if abs(out[r]) < abs(request[r]) * unlimited - 1e-15:
            limited = True
    ratio = math.sqrt(got) / math.sqrt(req) if req > 0.0 else 1.0
    return out, max_safe, ratio, limited


@numba.njit(cache=True)
def parallel_ratio(a, b):
    """Return ``|b| / |a|`` when ``a`` and ``b`` point the same way, else 0."""
    na = math.sqrt(np.sum(a * a))
    nb = math.sqrt(np.sum(b * b))
    if na > 0.0 and nb > 0.0 and np.sum(a * b) >= (1.0 - 1e-12) * na * nb:
        return nb / na
    return 0.0


@numba.njit(cache=True)
def delayed_speed(unit_travel, limit, delay, speed_per_scale):
    """
    Return the largest scale ``s`` with ``s v t_d + D s^2 <= limit`` (closed form).

    :param unit_travel: ``D``, the braked travel at unit scale [m or rad]
    :param limit: allowed travel [m or rad]
    :param delay: brake delay ``t_d`` [s], during which the tool keeps its speed
    :param speed_per_scale: ``v``, the speed at unit scale [m/s or rad/s]
    """
    b = delay * speed_per_scale
    if unit_travel <= 0.0:
        return math.inf if b <= 0.0 else limit / b
    return (-b + math.sqrt(b * b + 4.0 * unit_travel * limit)) / (2.0 * unit_travel)


@numba.njit(cache=True)
def paper_scale(v_norm, w_norm, v_max, w_max, stop_distance, stop_angle, delay, margin):
    """
    Return the paper's allowed multiple of a twist (brake delay and margin included).

    The paper's travel grows as the square of speed / V_max. NaN when a commanded part has no
    positive safe speed (the brakes cannot resist it).
    """
    scale = math.inf
    if v_norm > 0.0:
        if not v_max > 0.0:
            return math.nan
        scale = delayed_speed(stop_distance * (v_norm / v_max) ** 2, stop_distance, delay,
                              v_norm)
    if w_norm > 0.0:
        if not w_max > 0.0:
            return math.nan
        scale = min(scale, delayed_speed(stop_angle * (w_norm / w_max) ** 2, stop_angle, delay,
                                         w_norm))
    return margin * scale


# what sets an allowed scale, as cap_scale returns it (governor.BINDINGS names them)
ESTIMATOR, LINEAR_CAP, ANGULAR_CAP, JOINT_RATE = 0, 1, 2, 3


@numba.njit(cache=True)
def cap_scale(scale, v_norm, w_norm, max_linear, max_angular, rate_bound):
    """Return the estimator's scale lowered by the speed caps and joint-rate limits, and why."""
    binding = ESTIMATOR
    if v_norm > 0.0 and max_linear / v_norm < scale:
        scale, binding = max_linear / v_norm, LINEAR_CAP
    if w_norm > 0.0 and max_angular / w_norm < scale:
        scale, binding = max_angular / w_norm, ANGULAR_CAP
    if rate_bound < scale:
        scale, binding = rate_bound, JOINT_RATE
    return scale, binding


@numba.njit(cache=True)
def fill_configuration(out, q, plain_q, plain_k, spun_q, spun_k):
    """Write joint positions into pinocchio's configuration vector (cos, sin when continuous)."""
    for i in range(plain_q.shape[0]):
        out[plain_q[i]] = q[plain_k[i]]
    for i in range(spun_q.shape[0]):
        out[spun_q[i]] = math.cos(q[spun_k[i]])
        out[spun_q[i] + 1] = math.sin(q[spun_k[i]])


# The packed parameters of paper_step, in one vector (governor.pack_parameters fills it): the
# scalars at these indices, then the mass properties, then the brake torques and the joint-rate
# limits (N each, from P_JOINTS).
(P_MODE, P_LINEAR_FULL_SCALE, P_ANGULAR_FULL_SCALE, P_MAX_LINEAR, P_MAX_ANGULAR, P_DAMPING,
 P_DIRECTION_TOLERANCE, P_STOP_DISTANCE, P_STOP_ANGLE, P_DELAY, P_MARGIN, P_THRESHOLD,
 P_NOMINAL_LINEAR, P_NOMINAL_ANGULAR, P_SIGN_ZERO, P_UNLIMITED, P_BASE_MASS,
 P_PAYLOAD_MASS) = range(18)
P_BASE_COM, P_BASE_INERTIA, P_PAYLOAD_COM, P_PAYLOAD_INERTIA, P_JOINTS = 18, 21, 30, 33, 42
# the modes of paper_step beside those of mode_candidate
CLIP = 2
# what paper_step did: governed the command, found no motion commanded, found the Jacobian not
# finite, or found no speed allowed along a direction (the governor words why from the estimate)
GOVERNED, NO_MOTION, NON_FINITE_JACOBIAN, REFUSED = 0, 1, 2, 3


@numba.njit(cache=True)
def all_finite(x):
    """Return whether every element of a vector is finite (no numpy reduction to wake up)."""
    for v in x:
        if not math.isfinite(v):
            return False
    return True


@numba.njit(cache=True)
def _any(x):
    for v in x:
        if v != 0.0:
            return True
    return False


@numba.njit(cache=True)
def _paper_allowed(jac, jinv, direction, prm, tip, rot_base_command, rot_tool_command):
    """
    Run ``Governor.allowed`` for the paper's estimator.

    :returns: the scale (0 when none is allowed), what binds it, the estimator's scale limit
        (NaN when the estimate is unusable) and the parts of the estimate
    """
    n = jac.shape[1]
    qdot, residual, brake, wrench, x = paper_estimate(
        jac, jinv, direction, prm[P_JOINTS:P_JOINTS + n], prm[P_BASE_MASS],
        prm[P_BASE_COM:P_BASE_COM + 3], prm[P_BASE_INERTIA:P_BASE_INERTIA + 9].reshape(3, 3),
        prm[P_PAYLOAD_MASS], prm[P_PAYLOAD_COM:P_PAYLOAD_COM + 3],
        prm[P_PAYLOAD_INERTIA:P_PAYLOAD_INERTIA + 9].reshape(3, 3), rot_base_command,
        rot_tool_command, tip, prm[P_STOP_DISTANCE], prm[P_STOP_ANGLE], prm[P_SIGN_ZERO],
        prm[P_JOINTS + n:P_JOINTS + 2 * n])
    limit = math.nan
    scale, binding = 0.0, ESTIMATOR
    if math.isfinite(residual) and math.isfinite(x[8]) and \
            not residual > prm[P_DIRECTION_TOLERANCE]:
        limit = paper_scale(x[9], x[10], x[6], x[7], prm[P_STOP_DISTANCE], prm[P_STOP_ANGLE],
                            prm[P_DELAY], prm[P_MARGIN])
        if limit >= 0.0 and math.isfinite(limit):
            scale, binding = cap_scale(limit, x[9], x[10], prm[P_MAX_LINEAR],
                                       prm[P_MAX_ANGULAR], x[11])
    return scale, binding, limit, qdot, residual, brake, wrench, x


@numba.njit(cache=True)
def paper_step(j_tool, j_base, m_base, m_tool, m_cmd, cmd, prm):
    """
    Run ``Governor._step`` with the paper's estimator, from pinocchio's frame data, in one call.

    :param j_tool: tool frame's world-aligned Jacobian, columns in joint order
    :param j_base: base frame's world-aligned Jacobian
    :param m_base: 4 x 4 world placements of the base, tool and command frames
    :param cmd: the command ``[v; w]``, finite
    :param prm: the packed parameters (``P_*``)
    :returns: ``code`` (GOVERNED, NO_MOTION, NON_FINITE_JACOBIAN or REFUSED); ``out``,
        ``max_safe``, ``scale`` (output / request), ``limited``, the output's allowed multiple
        and what binds it, the full-deflection bits, the first estimate's ``v_max`` and
        ``w_max`` (when GOVERNED); then the estimator's ``scale_limit`` and the ``qdot``,
        ``residual``, ``brake``, ``wrench`` and scalars (those of :func:`paper_estimate`) of
        the output's direction (GOVERNED) or of the refused one (REFUSED)
    """
    nothing = np.zeros(0)
    # what follows the code when there is no output, or no estimate either
    no_output = (nothing, nothing, 0.0, False, 0.0, 0, 0, 0.0, 0.0)
    no_estimate = (0.0, nothing, 0.0, nothing, nothing, nothing)
    jac, tip, base_cmd, tool_cmd = relative_kinematics(
        j_tool, j_base, m_tool[:3, 3], m_base[:3, 3], m_base[:3, :3], m_tool[:3, :3],
        m_cmd[:3, :3])
    if not math.isfinite(jac.sum()):
        return (NON_FINITE_JACOBIAN,) + no_output + no_estimate
    mode = int(prm[P_MODE])
    if mode == CLIP:
        stick, intent = cmd, cmd
    else:
        stick, intent = stick_intent(cmd, prm[P_LINEAR_FULL_SCALE], prm[P_ANGULAR_FULL_SCALE],
                                     prm[P_MAX_LINEAR], prm[P_MAX_ANGULAR])
    if not _any(intent):
        return (NO_MOTION,) + no_output + no_estimate
    jinv = damped_pinv(jac, prm[P_DAMPING])
    first = _paper_allowed(jac, jinv, intent, prm, tip, base_cmd, tool_cmd)
    if first[0] <= 0.0:
        return (REFUSED,) + no_output + first[2:]
    full = 0
    if mode == CLIP:
        candidate, request, second = cmd, cmd, first
    else:
        candidate, request, full = mode_candidate(
            stick, first[0] * intent, mode, prm[P_THRESHOLD], prm[P_NOMINAL_LINEAR],
            prm[P_NOMINAL_ANGULAR])
        if not _any(candidate):
            return (NO_MOTION,) + no_output + no_estimate
        ratio = parallel_ratio(candidate, intent)
        if ratio > 0.0:
            # same direction: the allowed multiple only changes with the length
            second = (first[0] * ratio, first[1], first[2], first[3], first[4], first[5],
                      first[6], first[7])
        else:
            second = _paper_allowed(jac, jinv, candidate, prm, tip, base_cmd, tool_cmd)
            if second[0] <= 0.0:
                return (REFUSED,) + no_output + second[2:]
    out, max_safe, scale, limited = finish(candidate, request, second[0], prm[P_UNLIMITED])
    return (GOVERNED, out, max_safe, scale, limited, second[0], second[1], full, first[7][6],
            first[7][7]) + second[2:]
