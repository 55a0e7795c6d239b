"""
Brake slip torques from recorded braked stops, with confidence intervals.

The chain is the free-floating base + arm + payload of ``braked_stop`` at zero momentum
(:class:`~rms_rate_governor.core.braked_stop.FloatingChain`): ``H(q) qddot + c(q, qdot) = f``.
Its kinetic energy is ``K = qdot' H(q) qdot / 2`` and ``c = Hdot qdot - dK/dq``, so row ``i`` of
the dynamics is ``d/dt (H_i. qdot) - dK/dq_i = f_i``: the joint's generalized momentum
``p_i = H_i. qdot``, less the time integral of ``dK/dq_i``, changes at the joint's torque. Each row
holds one joint's torque only, whatever the other joints do. While joint ``i`` slips, its torque
is the brake's, ``-T_i sign(qdot_i)``, so

``P_i(t) = H_i.(q) qdot - integral of dK/dq_i dt = P_i(t0) - sign(qdot_i) T_i (t - t0)``:

a straight line whose slope is the slip torque. The fit needs the joint rates once (measured, or
differentiated positions), never the accelerations, and pools every slipping stretch of every
stop into one least-squares slope per joint (an intercept per stretch).

A joint held by its brake during a whole stop has ``P_j`` changing at its holding torque, which
its slip torque is at least: :func:`holding_line` and :func:`holding_bound` give a one-sided
lower bound from one slope over each held span, and no estimate.

The interval is the least-squares slope plus or minus a Student t quantile times its standard
error, the standard error Newey-West's (residual-based, Bartlett weights), which stays honest when
neighbouring samples' errors are correlated, as differentiated positions' are. The intervals are
simultaneous: the governor's guarantee covers the whole box of torques, so with ``m`` fitted
joints each interval is at level ``1 - (1 - confidence) / m`` (Bonferroni), and all ``m`` hold
the truth together with probability at least ``confidence``.

Layer: core (numpy, numba, pinocchio; no ROS).
"""

from dataclasses import dataclass, field
import math
from statistics import NormalDist
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .braked_stop import Bodies, FloatingChain

# step of the central differences of H for dK/dq [rad]
_DQ = 1e-6


class BrakeFitError(ValueError):
    """The record cannot give a fit (no stop in it, too short, inconsistent)."""


@dataclass(frozen=True)
class FitSettings:
    """
    How stops are found and fitted.

    :param rest_rate: a joint rate at most this is at rest [rad/s]; it must stay clear of the
        rates' noise (10 standard deviations in the bundled bags, 5 with twice their noise)
    :param min_run: fewest consecutive samples of a slipping stretch that is fitted
    :param onset_margin: samples closer than this after the onset are not fitted [s]
    :param smoothing: half-width of the local quadratic that differentiates positions [s]
    :param confidence: joint level of the fitted joints' intervals (each at
        ``1 - (1 - confidence) / m`` with ``m`` fitted joints, Bonferroni); the lower bounds
        are one-sided at ``(1 + confidence) / 2``
    """

    rest_rate: float = 2e-4
    min_run: int = 8
    onset_margin: float = 0.4
    smoothing: float = 0.4
    confidence: float = 0.99


@dataclass(frozen=True)
class JointRecord:
    """
    Joint states of one recording, in joint order.

    :param time: stamps [s], increasing
    :param position: one row per stamp [rad]
    :param velocity: measured rates [rad/s], or None (then positions are differentiated)
    :param name: where it came from
    """

    time: np.ndarray
    position: np.ndarray
    velocity: Optional[np.ndarray]
    name: str = ''


@dataclass(frozen=True)
class StopData:
    """
    One braked stop found in a record.

    :param record: the record's name
    :param index: the stop's number in its record (from 0)
    :param time: stamps from the start of motion to rest [s]
    :param position: [rad]
    :param rate: measured or differentiated rates [rad/s]
    :param onset: the brakes' onset [s] (found as the kink of the rates)
    :param fit_from: the first sample fitted (index into ``time``)
    :param derived: True when the rates are differentiated positions
    """

    record: str
    index: int
    time: np.ndarray
    position: np.ndarray
    rate: np.ndarray
    onset: float
    fit_from: int
    derived: bool


@dataclass
class JointFit:
    """
    One joint's result.

    :param status: ``fitted`` (slipped long enough to fit in some stop), ``slipped_briefly``
        (slipped after the onset in some stop, never long enough to fit: no number, no
        bound), ``lower_bound`` (held from the onset on in every stop) or ``no_data``
    :param torque: the least-squares slip torque [N m] (None unless fitted)
    :param low: the interval's lower end [N m]: noise and the model error common to a stop
        (see :func:`_model_error`), at ``level``
    :param high: the interval's upper end [N m]
    :param std_error: the Newey-West standard error [N m] (the noise's)
    :param level: the two-sided level of this joint's own interval (Bonferroni's share)
    :param noise_low: the interval of the noise alone (Newey-West error, Student t with the
        samples' degrees of freedom), as before the model error was counted [N m]
    :param noise_high: [N m]
    :param dof: Satterthwaite's effective degrees of freedom of the Newey-West variance
    :param stop_torques: ``label: (torque, standard error)`` of the joint fitted in each stop
        alone [N m]
    :param model_error: standard deviation of the model error common to one stop, relative to
        the torque (pooled over the joints that slip in several stops; 0 if none does)
    :param model_dof: its degrees of freedom (0: not estimated)
    :param lower_bound: the largest holding torque found while held, one-sided bound [N m]
    :param samples: samples fitted
    :param stretches: slipping stretches fitted
    :param slipped_in: stops (record:index) in which it slipped
    :param held_in: stops in which it was held from the brakes' onset on
    :param brief_in: stops in which it slipped after the onset, too briefly to fit
    """

    status: str
    torque: Optional[float] = None
    low: Optional[float] = None
    high: Optional[float] = None
    std_error: Optional[float] = None
    level: Optional[float] = None
    noise_low: Optional[float] = None
    noise_high: Optional[float] = None
    dof: Optional[float] = None
    stop_torques: dict = field(default_factory=dict)
    model_error: float = 0.0
    model_dof: int = 0
    lower_bound: float = 0.0
    samples: int = 0
    stretches: int = 0
    slipped_in: List[str] = field(default_factory=list)
    held_in: List[str] = field(default_factory=list)
    brief_in: List[str] = field(default_factory=list)


def t_quantile(p: float, dof: float) -> float:
    """
    Return Student's t quantile at ``p`` with ``dof`` degrees of freedom.

    Cornish-Fisher expansion about the normal quantile (Abramowitz and Stegun 26.7.5); its error
    is below 1e-3 from 10 degrees of freedom on, and the fits have hundreds.
    """
    z = NormalDist().inv_cdf(p)
    z3, z5, z7 = z ** 3, z ** 5, z ** 7
    n = float(dof)
    return (z + (z3 + z) / (4 * n) + (5 * z5 + 16 * z3 + 3 * z) / (96 * n ** 2) +
            (3 * z7 + 19 * z5 + 17 * z3 - 15 * z) / (384 * n ** 3))


def rates_from_positions(time: np.ndarray, position: np.ndarray, half_width: float
                         ) -> np.ndarray:
    """
    Return joint rates as the slope of a local quadratic through the positions.

    Each sample's rate is the derivative at its stamp of the least-squares quadratic through
    every sample within ``half_width`` of it (stamps as recorded, gaps included).

    :param time: [s]
    :param position: one row per stamp [rad]
    :param half_width: [s]
    """
    time = np.asarray(time, dtype=float)
    position = np.asarray(position, dtype=float)
    rates = np.zeros_like(position)
    lo = np.searchsorted(time, time - half_width, side='left')
    hi = np.searchsorted(time, time + half_width, side='right')
    for k in range(time.size):
        dt = time[lo[k]:hi[k]] - time[k]
        if dt.size < 3:
            raise BrakeFitError(f'fewer than 3 samples within {half_width} s of t = '
                                f'{time[k]:.3f} s: cannot differentiate the positions')
        basis = np.stack((np.ones_like(dt), dt, dt * dt), axis=1)
        coef, *_ = np.linalg.lstsq(basis, position[lo[k]:hi[k]], rcond=None)
        rates[k] = coef[1]
    return rates


def _runs(mask: np.ndarray) -> List[Tuple[int, int]]:
    """Return ``(start, end)`` (end exclusive) of the runs of True in ``mask``."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def _onset(time: np.ndarray, rate: np.ndarray, drop: float = 0.9, window: float = 0.5
           ) -> float:
    """
    Return the brakes' onset: the kink from constant rates to braking.

    First a global guess: over the samples up to the one where the rates' norm has fallen
    below ``drop`` times its largest (after that largest), every joint's rate is fitted with a
    constant up to a candidate onset and a line from it (continuous), and the candidate with
    the least total squared residual is taken. A joint that the brakes speed up before it slows
    bends that line, so the guess is refined within ``window`` of it: the onset is the sample
    where a kink, fitted over ``window`` on either side, improves most on one straight line.
    A stop recorded from its onset finds it at its first sample.
    """
    speed = np.linalg.norm(rate, axis=1)
    peak = int(np.argmax(speed))
    below = np.flatnonzero(speed[peak:] < drop * speed[peak])
    upto = peak + (int(below[0]) if below.size else speed.size - peak)
    upto = max(upto, min(4, speed.size))
    t = time[:upto]
    best, guess = math.inf, 0
    for k in range(upto - 1):
        basis = np.stack((np.ones_like(t), np.maximum(t - time[k], 0.0)), axis=1)
        coef, *_ = np.linalg.lstsq(basis, rate[:upto], rcond=None)
        rss = float(np.sum((rate[:upto] - basis @ coef) ** 2))
        if rss < best:
            best, guess = rss, k
    gain, at = 0.0, guess
    for k in range(time.size):
        if abs(time[k] - time[guess]) > window:
            continue
        sel = np.abs(time - time[k]) <= window
        if not 0 < np.count_nonzero(time[sel] < time[k]) and k > 0:
            continue
        ts = time[sel] - time[k]
        line = np.stack((np.ones_like(ts), ts), axis=1)
        kink = np.concatenate((line, np.maximum(ts, 0.0)[:, None]), axis=1)
        rss = [float(np.sum((rate[sel] - b @ np.linalg.lstsq(b, rate[sel], rcond=None)[0]) ** 2))
               for b in (line, kink)]
        if rss[0] - rss[1] > gain:
            gain, at = rss[0] - rss[1], k
    return float(time[at])


def find_stops(record: JointRecord, settings: FitSettings = FitSettings()) -> List[StopData]:
    """
    Return the braked stops of a record: each motion that comes to rest before the record ends.

    A motion is a run of samples with some joint faster than ``rest_rate`` (longer than
    ``min_run``); a motion still going at the end of the record is no stop.
    """
    time = np.asarray(record.time, dtype=float)
    position = np.asarray(record.position, dtype=float)
    derived = record.velocity is None
    if time.size < 2 * settings.min_run:
        raise BrakeFitError(f'{record.name}: only {time.size} joint states')
    if np.any(np.diff(time) <= 0.0):
        raise BrakeFitError(f'{record.name}: stamps do not increase')
    rate = rates_from_positions(time, position, settings.smoothing) if derived else \
        np.asarray(record.velocity, dtype=float)
    moving = np.max(np.abs(rate), axis=1) > settings.rest_rate
    stops = []
    for start, end in _runs(moving):
        if end - start < settings.min_run or end >= time.size:
            continue
        # rest after it: the stop is complete only when some samples at rest follow
        upto = min(time.size, end + 1)
        sl = slice(start, upto)
        onset = _onset(time[sl], rate[sl])
        margin = settings.onset_margin + (settings.smoothing if derived else 0.0)
        fit_from = int(np.searchsorted(time[sl], onset + margin, side='left'))
        if upto - start - fit_from < settings.min_run:
            continue
        stops.append(StopData(record.name, len(stops), time[sl].copy(), position[sl].copy(),
                              rate[sl].copy(), onset, fit_from, derived))
    return stops


class BrakeFit:
    """
    The momentum lines of :mod:`brake_fit` for one chain and one set of mass properties.

    :param chain: the free-floating chain (the estimator's)
    :param bodies: its mass properties with the base and the payload
    """

    def __init__(self, chain: FloatingChain, bodies: Bodies):
        self.chain = chain
        self.bodies = bodies

    def momentum(self, time: np.ndarray, position: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """
        Return ``P = H(q) qdot - integral of dK/dq`` at every sample [N m s].

        The integral is the trapezoid rule over the stamps; ``dK/dq`` central differences of
        ``H`` at the sample's rates.
        """
        n_s, n = position.shape
        momentum = np.zeros((n_s, n))
        grad = np.zeros((n_s, n))
        for k in range(n_s):
            q, qdot = position[k], rate[k]
            h, _ = self.chain.dynamics(self.bodies, q, qdot)
            momentum[k] = h @ qdot
            for i in range(n):
                step = np.zeros(n)
                step[i] = _DQ
                hp, _ = self.chain.dynamics(self.bodies, q + step, qdot)
                hm, _ = self.chain.dynamics(self.bodies, q - step, qdot)
                grad[k, i] = 0.5 * qdot @ ((hp - hm) / (2.0 * _DQ)) @ qdot
        integral = np.concatenate((np.zeros((1, n)), np.cumsum(
            0.5 * (grad[1:] + grad[:-1]) * np.diff(time)[:, None], axis=0)))
        return momentum - integral

    def fit(self, stops: Sequence[StopData], settings: FitSettings = FitSettings()
            ) -> List[JointFit]:
        """Return every joint's :class:`JointFit` from the stops."""
        if not stops:
            raise BrakeFitError('no braked stop to fit')
        n = stops[0].position.shape[1]
        lag_extra = 0
        pieces = [[] for _ in range(n)]
        held_lines: List[List[Tuple[float, float, int]]] = [[] for _ in range(n)]
        fits = [JointFit('no_data') for _ in range(n)]
        labels = [f'{stop.record}:{stop.index}' for stop in stops]
        if len(set(labels)) < len(labels):
            # the labels say where each joint slipped or was held: they must be unique
            raise BrakeFitError(f'stops of one name given twice: {sorted(labels)}')
        for stop, label in zip(stops, labels):
            kinks: List[float] = []
            mom = self.momentum(stop.time, stop.position,
                                held_at_zero(stop.time, stop.rate, settings, kinks))
            sl = slice(stop.fit_from, stop.time.size)
            t, r, p = stop.time[sl], stop.rate[sl], mom[sl]
            trim = settings.smoothing if stop.derived else 0.0
            clean = np.ones(t.size, dtype=bool)
            lag_stop = 0
            if stop.derived:
                period = float(np.median(np.diff(stop.time)))
                lag_stop = int(math.ceil(2.0 * settings.smoothing / period))
                lag_extra = max(lag_extra, lag_stop)
                # a differentiated rate is smeared over the smoothing window about every
                # joint's stick or breakaway, and the momentum with it through H
                for when in kinks:
                    clean &= np.abs(t - when) > settings.smoothing + period
            slipping_any = np.zeros(t.size, dtype=bool)
            for i in range(n):
                fast = np.abs(r[:, i]) > settings.rest_rate
                found = False
                for sign in (1.0, -1.0):
                    for a, b in _runs(fast & (np.sign(r[:, i]) == sign)):
                        slipping_any[a:b] = True
                        # a differentiated rate is smeared over the smoothing window
                        keep = (t >= t[a] + (trim if a > 0 else 0.0)) & (t <= t[b - 1] - trim)
                        keep[:a] = False
                        keep[b:] = False
                        keep &= clean
                        if np.count_nonzero(keep) >= settings.min_run:
                            pieces[i].append((t[keep], p[keep, i], sign, label))
                            found = True
                if found:
                    fits[i].slipped_in.append(label)
            # held or slipped is decided from the brakes' onset on, not from the first fitted
            # sample: a joint that stops within the onset margin slipped, it was not held
            onset_at = int(np.searchsorted(stop.time, stop.onset, side='left'))
            moved = np.any(np.abs(stop.rate[onset_at:]) > settings.rest_rate, axis=0)
            for i in range(n):
                if label in fits[i].slipped_in:
                    continue
                if moved[i]:
                    # too briefly to fit; and its momentum bounds nothing, it was not held
                    fits[i].brief_in.append(label)
                    continue
                fits[i].held_in.append(label)
                # one line over the whole span in which others slip, without the samples that
                # differentiated positions smear
                span = slipping_any & clean
                line = holding_line(t[span], p[span, i], _newey_west_lag(
                    int(np.count_nonzero(span)), lag_stop))
                if line is not None:
                    held_lines[i].append(line)
        # simultaneous intervals: Bonferroni over the joints that get one
        level = 1.0 - (1.0 - settings.confidence) / max(1, sum(1 for p in pieces if p))
        for i in range(n):
            fits[i].lower_bound = holding_bound(held_lines[i], settings)
            if pieces[i]:
                _slope_fit(fits[i], pieces[i], level, lag_extra)
                for label in fits[i].slipped_in:
                    alone = JointFit('no_data')
                    _slope_fit(alone, [piece for piece in pieces[i] if piece[3] == label],
                               level, lag_extra)
                    fits[i].stop_torques[label] = (alone.torque, alone.std_error)
            elif fits[i].brief_in:
                fits[i].status = 'slipped_briefly'
            elif fits[i].held_in:
                fits[i].status = 'lower_bound'
        _model_error(fits, level)
        return fits


def held_at_zero(time: np.ndarray, rate: np.ndarray, settings: FitSettings,
                 transitions: Optional[List[float]] = None) -> np.ndarray:
    """
    Return the rates with every held joint's set to its true zero.

    A joint is held during a run of at least ``min_run`` samples at most ``rest_rate``, but not
    all of such a run: a joint about to stick, or just broken loose, moves slower than
    ``rest_rate`` for a while. So the line through the ``min_run`` moving samples next to the
    run is followed to its zero, and only the samples beyond it, less one, are set to zero. A
    held joint's rate noise would otherwise enter every other joint's momentum through ``H``'s
    coupling terms.

    :param transitions: when given, the times found where a joint sticks or breaks loose are
        appended to it [s]
    """
    out = np.array(rate, dtype=float)
    n_s = out.shape[0]
    m = settings.min_run
    for j in range(out.shape[1]):
        for a, b in _runs(np.abs(out[:, j]) <= settings.rest_rate):
            if b - a < m:
                continue
            first, last = a, b
            if a > 0:
                # moving before: it sticks where the line through the last moving samples ends
                sel = slice(max(0, a - m), a)
                when = _zero_time(time[sel], rate[sel, j])
                first = max(a, int(np.searchsorted(time, when, side='right')) + 1)
                if transitions is not None:
                    transitions.append(when)
            if b < n_s:
                sel = slice(b, min(n_s, b + m))
                when = _zero_time(time[sel], rate[sel, j])
                last = min(b, int(np.searchsorted(time, when, side='left')) - 1)
                if transitions is not None:
                    transitions.append(when)
            if last > first:
                out[first:last, j] = 0.0
    return out


def _zero_time(time: np.ndarray, rate: np.ndarray) -> float:
    """Return where the least-squares line through the rates crosses zero (flat: its mean time)."""
    if time.size < 2:
        return float(time[0])
    slope, offset = np.polyfit(time - time[0], rate, 1)
    if slope == 0.0 or not math.isfinite(-offset / slope):
        return float(time.mean())
    return float(time[0] - offset / slope)


def _newey_west_lag(n: int, extra: int) -> int:
    return max(int(math.floor(4.0 * (n / 100.0) ** (2.0 / 9.0))), extra)


def _slope_fit(fit: JointFit, pieces, level: float, lag_extra: int) -> None:
    """
    Fit one slope with an intercept per stretch, its noise interval at two-sided ``level``.

    ``low`` and ``high`` are the noise interval until :func:`_model_error` widens them.
    ``noise_low`` and ``noise_high`` are the interval as it was before the model error and the
    effective degrees of freedom were counted (Student t with the samples' degrees of freedom),
    kept for comparison.
    """
    sxx = sxy = 0.0
    centred = []
    for t, p, sign, _ in pieces:
        x = -sign * (t - t[0])
        xc, yc = x - x.mean(), p - p.mean()
        centred.append((xc, yc))
        sxx += float(xc @ xc)
        sxy += float(xc @ yc)
    slope = sxy / sxx
    n_obs = sum(xc.size for xc, _ in centred)
    lag = _newey_west_lag(n_obs, lag_extra)
    meat = 0.0
    # Satterthwaite: the Newey-West variance is a quadratic form e' A e of the errors, with
    # A = D W D (D the regressor, W the Bartlett weights); with white errors its degrees of
    # freedom are tr(A)^2 / tr(A^2)
    trace = trace_sq = 0.0
    for xc, yc in centred:
        u = xc * (yc - slope * xc)
        meat += float(u @ u)
        x2 = xc * xc
        trace += float(x2.sum())
        trace_sq += float(x2 @ x2)
        for ell in range(1, min(lag, u.size - 1) + 1):
            weight = 1.0 - ell / (lag + 1.0)
            meat += 2.0 * weight * float(u[ell:] @ u[:-ell])
            trace_sq += 2.0 * weight ** 2 * float(x2[ell:] @ x2[:-ell])
    dof = n_obs - len(pieces) - 1
    se = math.sqrt(max(meat, 0.0) * n_obs / max(dof, 1)) / sxx
    half = t_quantile(0.5 + level / 2.0, dof) * se
    fit.status = 'fitted'
    fit.torque, fit.std_error, fit.level = slope, se, level
    fit.noise_low, fit.noise_high = slope - half, slope + half
    fit.dof = min(float(dof), trace * trace / trace_sq)
    half = t_quantile(0.5 + level / 2.0, max(fit.dof, 1.0)) * se
    fit.low, fit.high = slope - half, slope + half
    fit.samples, fit.stretches = n_obs, len(pieces)


def _model_error(fits: Sequence[JointFit], level: float) -> None:
    """
    Widen the fitted joints' intervals by the model's error common to a stop.

    The model's own error (the integration, the brakes' stick and slip, what the rigid model
    leaves out) is common to the samples of a stop, so the noise interval does not hold it. A
    joint that slips in ``k >= 2`` stops shows it as the spread of its torques fitted stop by
    stop beyond their noise (their standard errors). The relative spread is pooled over those
    joints by DerSimonian and Laird's moment estimator, ``tau^2 = max(0, (Q - d) / c)`` with
    ``Q`` the weighted squared deviations of each joint's per-stop torques (relative to their
    weighted mean, weights ``1 / se^2``), ``d`` the sum of ``k - 1`` and ``c`` its
    normalization; it takes a relative error of one size for every joint, which is what lets a
    joint that slips in one stop only be given one. A joint's model error is then ``tau T``
    times ``sqrt(sum w^2) / sum w`` over its stops (``1`` for one stop, ``1 / sqrt(k)`` for
    ``k`` alike), added in quadrature to its noise's standard error, and the interval at
    ``level`` uses Student's t with Welch and Satterthwaite's degrees of freedom of the sum.
    """
    q = d = c = 0.0
    for fit in fits:
        if fit.status != 'fitted' or len(fit.stop_torques) < 2:
            continue
        values = np.array([t for t, _ in fit.stop_torques.values()])
        weights = np.array([1.0 / se ** 2 for _, se in fit.stop_torques.values()])
        mean = float(weights @ values / weights.sum())
        rel, w_rel = values / mean, weights * mean ** 2
        centre = float(w_rel @ rel / w_rel.sum())
        q += float(w_rel @ (rel - centre) ** 2)
        d += values.size - 1
        c += float(w_rel.sum() - (w_rel @ w_rel) / w_rel.sum())
    tau = math.sqrt(max(0.0, (q - d) / c)) if d > 0 else 0.0
    for fit in fits:
        if fit.status != 'fitted':
            continue
        fit.model_error, fit.model_dof = tau, int(d)
        if tau == 0.0:
            continue
        weights = np.array([1.0 / se ** 2 for _, se in fit.stop_torques.values()])
        model = tau * abs(fit.torque) * math.sqrt(float(weights @ weights)) / weights.sum()
        total = fit.std_error ** 2 + model ** 2
        dof = total ** 2 / (fit.std_error ** 4 / fit.dof + model ** 4 / d)
        half = t_quantile(0.5 + level / 2.0, max(dof, 1.0)) * math.sqrt(total)
        fit.low, fit.high = fit.torque - half, fit.torque + half


def holding_line(time: np.ndarray, momentum: np.ndarray, lag: int
                 ) -> Optional[Tuple[float, float, int]]:
    """
    Return a held joint's momentum slope over a whole held span, its error and its dof.

    The least-squares slope through samples ``(t_k, P_k)`` is a weighted mean of the
    difference quotients ``(P_k+1 - P_k) / (t_k+1 - t_k)`` with weights that are all >= 0 and
    sum to 1, and each quotient is the mean holding torque between the two samples. So the
    slope's magnitude is at most the largest holding torque while the joint is held, which is
    at most its slip torque, however the holding torque varies. The standard error is
    Newey-West's (Bartlett weights, ``lag``); a holding torque that varies only adds to the
    residuals, and so to the error. None with fewer than 6 samples.

    :param time: samples of the span [s] (gaps allowed: the joint is held across them)
    :param momentum: the joint's ``P`` at them [N m s]
    :param lag: Newey-West lag [samples]
    """
    if time.size < 6:
        return None
    t = time - time.mean()
    p = momentum - momentum.mean()
    sxx = float(t @ t)
    slope = float(t @ p) / sxx
    u = t * (p - slope * t)
    meat = float(u @ u)
    for ell in range(1, min(lag, u.size - 1) + 1):
        meat += 2.0 * (1.0 - ell / (lag + 1.0)) * float(u[ell:] @ u[:-ell])
    dof = t.size - 2
    se = math.sqrt(max(meat, 0.0) * t.size / dof) / sxx
    return abs(slope), se, dof


def holding_bound(lines: Sequence[Tuple[float, float, int]], settings: FitSettings) -> float:
    """
    Return a one-sided lower bound on a held joint's slip torque from its held stops' lines.

    Each :func:`holding_line` gives ``|slope| - q se``; the bound is the largest of them, with
    ``q`` the t quantile at ``1 - (1 - confidence) / (2 K)`` for ``K`` lines (Bonferroni over
    the stops), so that the largest is below the slip torque at one-sided
    ``(1 + confidence) / 2``. 0 when none is clear of its noise.
    """
    if not lines:
        return 0.0
    alpha = (1.0 - settings.confidence) / 2.0 / len(lines)
    return max(0.0, max(slope - t_quantile(1.0 - alpha, dof) * se for slope, se, dof in lines))


def simulate_rates(chain: FloatingChain, bodies: Bodies, torques: Sequence[float],
                   q0: Sequence[float], qdot0: Sequence[float], times: Sequence[float],
                   step: float = 2e-3) -> np.ndarray:
    """
    Return the joint rates of a braked stop of the model at ``times`` (from ``times[0]``).

    The check of a fit: the estimator's chain braked with the fitted torques from a stop's
    measured state at its first fitted sample. Semi-implicit Euler with Coulomb brakes: a
    slipping joint whose rate would cross zero in a step sticks; a held joint whose holding
    torque exceeds its slip torque breaks loose, the way its load pushes it.

    :param torques: slip torques [N m]
    :param q0: [rad]
    :param qdot0: [rad/s]
    :param times: [s], increasing
    :param step: [s]
    """
    tau = np.asarray(torques, dtype=float)
    q = np.array(q0, dtype=float)
    v = np.array(qdot0, dtype=float)
    n = q.size
    held = v == 0.0
    signs = np.sign(v)
    times = np.asarray(times, dtype=float)
    out = np.zeros((times.size, n))
    t = float(times[0])
    k = 0
    while k < times.size:
        while k < times.size and times[k] <= t + 1e-12:
            out[k] = v
            k += 1
        h, c = chain.dynamics(bodies, q, v)
        for _ in range(n + 1):
            free = ~held
            torque = np.where(free, -tau * signs, 0.0)
            acc = np.zeros(n)
            if np.any(free):
                acc[free] = np.linalg.solve(h[np.ix_(free, free)], (torque - c)[free])
            hold = h @ acc + c
            over = np.where(held, np.abs(hold) - tau, -np.inf)
            worst = int(np.argmax(over))
            if over[worst] <= 0.0:
                break
            held[worst] = False
            signs[worst] = -math.copysign(1.0, hold[worst])
        new = v + step * acc
        crossed = ~held & (new * signs <= 0.0)
        new[crossed] = 0.0
        new[held] = 0.0
        held |= crossed
        q += step * new
        v = new
        t += step
    return out
