"""
``rms_brake_sim``: start the braking simulator at the governor's limits and measure the travel.

- ``paper-matrix``: the paper's 36 runs (3 payloads x 2 configurations x 6 axes).
- ``random --n N --seed S``: random reachable configurations, directions (translation, rotation
  or both) and payloads from 0 to 120 t.

For each run: the estimator's safe speed along the direction ("allowed"; "governed" is the
governor's limit after its joint-rate and absolute caps), the travel when braking from it, and
the true maximum safe speed (the speed at which the travel reaches the limit, by bisection);
efficiency = allowed / true maximum. A run counts as within its limits only when it came to rest.

With ``--brake-tolerance`` and ``--payload-mass-tolerance`` each run draws its own true brake
torques and payload mass for the simulator (seeded by ``--seed`` and the run's index), while the
estimator gets the nominal values and the tolerances.

Layer: sim (the MuJoCo simulator; uses the core).
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import math
import sys
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

from .brake_sim import BrakeSim, SimOptions
from ..core.governor import build_governor, urdf_text
from ..core.kernels import damped_pinv
from ..core.paper_tables import PAPER_CONFIGS, PAPER_NEW, PAPER_OLD, PAPER_TRAVEL, PAYLOADS
from ..core.params import build_config, cylinder_payload, ESTIMATORS, FT, load_yaml_parameters, \
    ParameterError, without_zones
from ..core.resources import data_path

AXES = ('x', 'y', 'z', 'roll', 'pitch', 'yaw')
# The simulator's precision: the tests bound the time-step and v^2-scaling errors below this.
SIM_PRECISION = 0.005

_CACHE: Dict[str, object] = {}


def _payload_config(name: str) -> Dict[str, object]:
    # the campaigns measure the travel and rotation against their limits: the bundled files'
    # keep-out zones (the payload bay) are cleared, so that no run is bound or zeroed by them
    return without_zones(load_yaml_parameters(data_path('config', f'srms_{name}.yaml')))


def _cached(key: str, make):
    if key not in _CACHE:
        if len(_CACHE) > 16:
            _CACHE.clear()
        _CACHE[key] = make()
    return _CACHE[key]


def _governor(values: Dict[str, object]):
    key = 'governor ' + json.dumps(values, sort_keys=True, default=str)
    return _cached(key, lambda: build_governor(build_config(values)))


def _sim(values: Dict[str, object], options: SimOptions) -> BrakeSim:
    key = 'sim ' + json.dumps(values, sort_keys=True, default=str) + repr(options)

    def make():
        cfg = build_config(values)
        return BrakeSim(cfg, urdf_text(cfg), options)
    return _cached(key, make)


def is_within(ratio: float, stopped: bool) -> bool:
    """
    Return whether a run counts as within its limits: at rest at the end, travel <= limit.

    :param ratio: travel / limit (the larger of the two)
    :param stopped: the run came to rest before the simulator's ``max_time``
    """
    return bool(stopped) and ratio <= 1.0


def draw_true_parameters(values: Dict[str, object], seed: int, index: int,
                         brake_tolerance: float,
                         payload_mass_tolerance: float) -> Dict[str, object]:
    """
    Draw one run's true brake torques and payload mass around the nominal ``values``.

    The draw depends only on ``seed`` and ``index`` (its own random stream), never on the
    order in which the runs are made. Each brake torque is uniform in ``[1 - brake_tolerance,
    1 + brake_tolerance]`` times its nominal value, the payload mass uniform in ``[1 -
    payload_mass_tolerance, 1 + payload_mass_tolerance]`` times nominal, its inertia scaled by
    the same factor and its centre of mass unchanged. Zero tolerances give the nominal values.

    :param values: the nominal parameters
    :param seed: the campaign's seed
    :param index: the run's index in the campaign
    :param brake_tolerance: relative half-width of the brake torques' box
    :param payload_mass_tolerance: relative half-width of the payload mass's interval
    :returns: ``values`` with the drawn ``brake_torques``, ``payload_mass`` and
        ``payload_inertia`` [N m, kg, kg m^2]
    """
    cfg = build_config(values)
    rng = np.random.default_rng([seed, index])
    brakes = cfg.brake_torques * rng.uniform(1.0 - brake_tolerance, 1.0 + brake_tolerance,
                                             size=cfg.brake_torques.size)
    factor = float(rng.uniform(1.0 - payload_mass_tolerance, 1.0 + payload_mass_tolerance))
    drawn = dict(values)
    drawn.update({'brake_torques': [float(x) for x in brakes],
                  'payload_mass': float(cfg.payload_mass * factor),
                  'payload_inertia': [float(x) * factor for x in cfg.payload_inertia]})
    return drawn


def with_true_parameters(cases: Sequence[Dict[str, object]], seed: int,
                         brake_tolerance: float = 0.0,
                         payload_mass_tolerance: float = 0.0) -> List[Dict[str, object]]:
    """
    Return the cases with each one's drawn true parameters as its simulator's ``sim_values``.

    :param seed: the campaign's seed; case ``k`` draws from ``(seed, k)``
    """
    return [dict(case, sim_values=draw_true_parameters(
        case['values'], seed, index, brake_tolerance, payload_mass_tolerance))
        for index, case in enumerate(cases)]


def run_case(case: Dict[str, object]) -> Dict[str, object]:
    """
    Run one case: governed limit, braked travel, true maximum by bisection.

    :param case: ``values`` (parameters), ``q`` [rad], ``direction`` (6), ``axis``,
        ``kind``, ``config``, ``old`` (SI or None), ``options`` (SimOptions fields),
        ``true_max`` (bool); the estimator's own settings are in ``values``. The optional
        ``sim_values`` are the simulator's true parameters (default: ``values``).
    """
    options = SimOptions(**case['options'])
    governor = _governor(case['values'])
    sim = _sim(case.get('sim_values', case['values']), options)
    cfg = governor.config
    q = np.asarray(case['q'], dtype=float)
    direction = np.asarray(case['direction'], dtype=float)
    state = governor.arm.state(q)
    allowed = governor.allowed(state, damped_pinv(state.jacobian, cfg.singularity_damping),
                               direction)
    axis = case['axis']
    kind = case.get('kind') or ('rotation' if axis in AXES[3:] else 'translation')
    # both limits hold for every command (a translation's stop also turns the tool)
    measure = 'both'
    turning = kind == 'rotation'
    limit = cfg.stop_angle if turning else None if kind == 'combined' else cfg.stop_distance
    started = time.perf_counter()
    # the estimator's own speed: what is under test (the governed limit adds the caps)
    est = allowed.estimate
    speed = float(est.scale_limit) if not allowed.reason and est is not None and \
        math.isfinite(est.scale_limit) else 0.0
    if speed > 0.0:
        ratio, result = sim.ratio(q, speed * direction, cfg.stop_distance, cfg.stop_angle,
                                  measure)
        travel = result.angle if turning else result.travel
        angle, stopped, stop_time = result.angle, result.stopped, result.stop_time
    else:
        ratio, travel, angle, stopped, stop_time = 0.0, 0.0, 0.0, True, 0.0
    # without an estimate, start from 0.05 m/s or 0.01 rad/s of the tool
    v, w = np.linalg.norm(direction[:3]), np.linalg.norm(direction[3:])
    fallback = min(0.05 / v if v else math.inf, 0.01 / w if w else math.inf)
    true_max = runs = None
    if case.get('true_max', True):
        true_max, runs = sim.true_max(q, direction, cfg.stop_distance, cfg.stop_angle, measure,
                                      guess=speed if speed > 0.0 else fallback)
    # does the simulator stop the chain? (with the bisection: a true maximum above 0)
    if speed > 0.0:
        stop_found = stopped
    elif true_max is not None:
        stop_found = true_max > 0.0
    else:
        stop_found = sim.run(q, fallback * direction).stopped
    return {
        'payload_kg': float(cfg.payload_mass), 'config': case['config'], 'axis': axis,
        'kind': kind,
        'q_rad': q.tolist(), 'direction': direction.tolist(),
        'limit': limit if limit is not None else [cfg.stop_distance, cfg.stop_angle],
        'allowed': float(speed), 'governed': float(allowed.scale),
        'binding': allowed.binding, 'reason': allowed.reason,
        'old': case.get('old'), 'travel': float(travel), 'angle': float(angle),
        'ratio': float(ratio), 'stopped': bool(stopped), 'stop_time': float(stop_time),
        'within': is_within(ratio, stopped),
        'stop_found': bool(stop_found),
        'true_brake_torques': sim.config.brake_torques.tolist(),
        'true_payload_mass': float(sim.config.payload_mass),
        'true_max': None if true_max is None else float(true_max),
        'efficiency': None if not true_max else float(speed / true_max),
        'sim_runs': runs, 'seconds': time.perf_counter() - started,
    }


def paper_cases(options: SimOptions, true_max: bool = True,
                overrides: Optional[Dict[str, object]] = None) -> List[Dict[str, object]]:
    """Return the paper's 36 cases (``overrides``: governor parameters, e.g. the estimator)."""
    cases = []
    for payload in PAYLOADS:
        values = _payload_config(payload)
        values.update(overrides or {})
        old_v, old_w = PAPER_OLD[payload]
        for config, degrees in PAPER_CONFIGS.items():
            for k, axis in enumerate(AXES):
                direction = np.zeros(6)
                direction[k] = 1.0
                cases.append({'values': values, 'q': np.radians(degrees).tolist(),
                              'direction': direction.tolist(), 'axis': axis,
                              'config': config, 'payload': payload,
                              'old': old_v * FT if k < 3 else math.radians(old_w),
                              'options': options.__dict__, 'true_max': true_max})
    return cases


def random_cases(n: int, seed: int, options: SimOptions, true_max: bool = True,
                 overrides: Optional[Dict[str, object]] = None) -> List[Dict[str, object]]:
    """
    Return ``n`` random cases.

    Configurations 5 deg inside the soft stops with the smallest singular value of the Jacobian
    above 0.05, a third each translation, rotation and combined directions, payload masses
    uniform in [0, 120 t] (at least 1 kg; the paper's cylinder shape).
    """
    rng = np.random.default_rng(seed)
    base = _payload_config('32k')
    governor = build_governor(build_config(base))
    arm = governor.arm
    margin = math.radians(5.0)
    cases = []
    while len(cases) < n:
        lower = np.where(np.isfinite(arm.lower), arm.lower, -math.pi) + margin
        upper = np.where(np.isfinite(arm.upper), arm.upper, math.pi) - margin
        q = rng.uniform(lower, upper)
        if np.linalg.svd(arm.state(q).jacobian, compute_uv=False)[-1] < 0.05:
            continue
        kind = ('translation', 'rotation', 'combined')[len(cases) % 3]
        v = rng.normal(size=3)
        w = rng.normal(size=3)
        v /= np.linalg.norm(v)
        w /= np.linalg.norm(w)
        if kind == 'translation':
            direction = np.concatenate((v, np.zeros(3)))
        elif kind == 'rotation':
            direction = np.concatenate((np.zeros(3), w))
        else:
            # 1 rad/s of rotation for every 2 to 20 m/s of translation
            direction = np.concatenate((v, w / rng.uniform(2.0, 20.0)))
        mass = max(1.0, float(rng.uniform(0.0, 120000.0)))
        values = dict(base)
        values.update(cylinder_payload(mass))
        values.update(overrides or {})
        cases.append({'values': values, 'q': q.tolist(), 'direction': direction.tolist(),
                      'axis': 'combined', 'kind': kind,
                      'config': f'random-{len(cases)}', 'old': None,
                      'options': options.__dict__, 'true_max': true_max})
    return cases


def run_cases(cases: Sequence[Dict[str, object]], jobs: int = 2) -> List[Dict[str, object]]:
    """Run cases on ``jobs`` processes (1: in this process)."""
    if jobs <= 1:
        return [run_case(c) for c in cases]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(run_case, cases, chunksize=1))


def _geomean(values: Sequence[float]) -> Optional[float]:
    values = [v for v in values if v and v > 0.0]
    return float(math.exp(sum(math.log(v) for v in values) / len(values))) if values else None


def summarize(runs: Sequence[Dict[str, object]]) -> Dict[str, object]:
    """
    Return the summary of a set of runs.

    A run that is not at rest at the end (``stopped`` false) never counts as within the limits.
    ``zero_allowed_stopping`` counts the runs allowed no speed although the simulator stops
    them (``stop_found``).
    """
    moving = [r for r in runs if r['allowed'] > 0.0]
    eff = [r['efficiency'] for r in moving if r['efficiency'] is not None]
    speedups = [r['allowed'] / r['old'] for r in runs if r['old']]
    within = sum(is_within(r['ratio'], r['stopped']) for r in runs)
    within_precision = sum(is_within(r['ratio'] / (1.0 + SIM_PRECISION), r['stopped'])
                           for r in runs)
    return {
        'n': len(runs),
        'within_limits': within / len(runs) if runs else None,
        'within_limits_with_precision': within_precision / len(runs) if runs else None,
        'simulator_precision': SIM_PRECISION,
        'zero_allowed': len(runs) - len(moving),
        'zero_allowed_stopping': sum(bool(r.get('stop_found')) for r in runs
                                     if r['allowed'] <= 0.0),
        'worst_ratio': max((r['ratio'] for r in runs), default=None),
        'median_efficiency': float(np.median(eff)) if eff else None,
        'geomean_efficiency': _geomean(eff),
        'min_efficiency': min(eff) if eff else None,
        'efficiency_percentiles': {str(p): float(np.percentile(eff, p))
                                   for p in (10, 25, 50, 75, 90)} if eff else None,
        'geomean_speedup_over_old': _geomean(speedups),
        'not_stopped': sum(not r['stopped'] for r in runs),
    }


def _units(axis: str):
    return (1.0 / FT, 'ft') if axis in AXES[:3] else (180.0 / math.pi, 'deg')


def format_paper_table(runs: Sequence[Dict[str, object]]) -> str:
    """Return the paper-style table, ours beside the paper's."""
    lines = ['| payload | config | axis | old | new: ours / paper | travel: ours / paper '
             '(limit) | true max | efficiency |', '|---|---|---|---|---|---|---|---|']
    for r in runs:
        k = AXES.index(r['axis'])
        names = {14515: '32K', 45359: '100K', 113398: '250K'}
        payload = names.get(round(r['payload_kg']), f'{r["payload_kg"]:.0f} kg')
        key = (r['config'], payload.lower())
        scale, unit = _units(r['axis'])
        limit = r['limit'] * scale
        paper_new = PAPER_NEW[key][k] if key in PAPER_NEW else math.nan
        paper_travel = PAPER_TRAVEL[key][k] if key in PAPER_TRAVEL else math.nan
        star = (' *' if r['ratio'] > 1.0 else '') + ('' if r['stopped'] else ' (not at rest)')
        true_max = '' if r['true_max'] is None else f'{r["true_max"] * scale:.3f}'
        eff = '' if r['efficiency'] is None else f'{r["efficiency"]:.3f}'
        lines.append(f'| {payload} | {r["config"]} | {r["axis"]} | {r["old"] * scale:.3f} | '
                     f'{r["allowed"] * scale:.3f} / {paper_new:.3f} | '
                     f'{r["travel"] * scale:.3f}{star} / {paper_travel:.3f} ({limit:.0f} {unit}) '
                     f'| {true_max} | {eff} |')
    return '\n'.join(lines) + ('\n(speeds in ft/s and deg/s; * over the limit; "not at rest": '
                               'still moving at max_time, over whatever its travel)')


def format_summary(summary: Dict[str, object]) -> str:
    """Return the summary as text."""
    def pct(x):
        return 'n/a' if x is None else f'{100.0 * x:.1f} %'

    def num(x):
        return 'n/a' if x is None else f'{x:.3f}'
    return (f'{summary["n"]} runs: within limits {pct(summary["within_limits"])} '
            f'({pct(summary["within_limits_with_precision"])} allowing the simulator\'s '
            f'{100 * SIM_PRECISION:g} % precision), worst travel/limit '
            f'{num(summary["worst_ratio"])}; efficiency median {num(summary["median_efficiency"])}'
            f', geometric mean {num(summary["geomean_efficiency"])}, min '
            f'{num(summary["min_efficiency"])}; speed-up over old '
            f'{num(summary["geomean_speedup_over_old"])}; zero allowed '
            f'{summary["zero_allowed"]} ({summary["zero_allowed_stopping"]} of them stopped by '
            f'the simulator); not stopped {summary["not_stopped"]} (never counted as within)')


def plot_runs(runs: Sequence[Dict[str, object]], path: str, title: str) -> None:
    """Write a PNG: travel / limit and efficiency per run."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(13, 7), sharex=True)
    x = np.arange(len(runs))
    ratios = [r['ratio'] for r in runs]
    top.bar(x, ratios, color=['tab:red' if v > 1.0 else 'tab:blue' for v in ratios])
    top.axhline(1.0, color='k', lw=1)
    top.set_ylabel('travel / limit')
    eff = [r['efficiency'] or 0.0 for r in runs]
    bottom.bar(x, eff, color='tab:green')
    bottom.axhline(1.0, color='k', lw=1)
    bottom.set_ylabel('allowed / true max')
    short = {'roll': 'R', 'pitch': 'P', 'yaw': 'Y', 'combined': 'c', 'translation': 't',
             'rotation': 'r'}
    labels = [f'{r["payload_kg"] / 1000:.0f}t {r["config"]}{short.get(r["axis"], r["axis"])}'
              if isinstance(r['config'], int) else
              f'{r["payload_kg"] / 1000:.0f}t {short[r["kind"]]}' for r in runs]
    bottom.set_xticks(x, labels, rotation=90, fontsize=6)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def parser() -> argparse.ArgumentParser:
    """Return the command line parser of ``rms_brake_sim``."""
    top = argparse.ArgumentParser(prog='rms_brake_sim', description=__doc__.split('\n')[1])
    sub = top.add_subparsers(dest='command', required=True)
    for name in ('paper-matrix', 'random'):
        p = sub.add_parser(name)
        p.add_argument('--estimator', default=ESTIMATORS[0], choices=ESTIMATORS,
                       help="the governor's estimator under test")
        p.add_argument('--json', action='store_true', help='print {"runs": [...], "summary"}')
        p.add_argument('--plot', metavar='FILE.png', help='write a chart')
        p.add_argument('--jobs', type=int, default=2, help='processes')
        p.add_argument('--no-true-max', action='store_true', help='skip the bisection')
        p.add_argument('--brake-delay', type=float, default=0.0,
                       help='brakes engage this long after t = 0, in the simulator and (unless '
                       '--estimator-delay) in the estimator [s]')
        p.add_argument('--estimator-delay', type=float, default=None,
                       help="the estimator's brake_delay [s] (default: --brake-delay)")
        p.add_argument('--speed-margin', type=float, default=1.0,
                       help="the estimator's speed_margin")
        p.add_argument('--compliance', type=float, default=None,
                       help='joint stiffness between brake and link, in the simulator and as '
                       "the estimator's joint_stiffness [N m/rad]")
        p.add_argument('--brake-tolerance', type=float, default=0.0,
                       help='each run draws its true brake torques uniform in [1 - R, 1 + R] '
                       'times nominal; the estimator gets brake_torque_tolerance R')
        p.add_argument('--payload-mass-tolerance', type=float, default=0.0,
                       help='each run draws its true payload mass (and inertia) uniform in '
                       '[1 - R, 1 + R] times nominal; the estimator gets payload_mass_tolerance R')
        p.add_argument('--timestep', type=float, default=SimOptions.timestep)
        if name == 'random':
            p.add_argument('--n', type=int, default=20)
        p.add_argument('--seed', type=int, default=1,
                       help='the random cases and the true brake torques and payload mass '
                       'of each run')
    return top


def campaign_cases(args: argparse.Namespace):
    """
    Return the cases of a parsed command line, and the estimator's parameter overrides.

    The estimator gets the nominal parameters with the declared tolerances and stiffness; each
    case's simulator its drawn true parameters (``sim_values``).

    :returns: (cases, overrides)
    """
    options = SimOptions(timestep=args.timestep, brake_delay=args.brake_delay,
                         compliance=args.compliance)
    overrides = {'estimator': args.estimator, 'speed_margin': args.speed_margin,
                 'brake_delay': args.brake_delay if args.estimator_delay is None
                 else args.estimator_delay,
                 'brake_torque_tolerance': [args.brake_tolerance],
                 'payload_mass_tolerance': args.payload_mass_tolerance}
    if args.compliance is not None:
        overrides['joint_stiffness'] = [args.compliance]
    if args.command == 'paper-matrix':
        cases = paper_cases(options, not args.no_true_max, overrides)
    else:
        cases = random_cases(args.n, args.seed, options, not args.no_true_max, overrides)
    cases = with_true_parameters(cases, args.seed, args.brake_tolerance,
                                 args.payload_mass_tolerance)
    return cases, overrides


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``rms_brake_sim``."""
    args = parser().parse_args(argv)
    started = time.perf_counter()
    try:
        cases, overrides = campaign_cases(args)
        runs = run_cases(cases, args.jobs)
    except (ParameterError, ValueError) as err:
        print(f'rms_brake_sim: {err}', file=sys.stderr)
        return 2
    summary = summarize(runs)
    summary.update(overrides)
    summary['simulator_brake_delay'] = args.brake_delay
    summary['simulator_compliance'] = args.compliance
    summary['seed'] = args.seed
    summary['wall_seconds'] = time.perf_counter() - started
    if args.plot:
        plot_runs(runs, args.plot, f'rms_brake_sim {args.command}, estimator {args.estimator}')
    if args.json:
        print(json.dumps({'runs': runs, 'summary': summary}, indent=1))
    else:
        if args.command == 'paper-matrix':
            print(format_paper_table(runs))
        print(format_summary(summary))
        print(f'{summary["wall_seconds"]:.1f} s wall')
    return 0


if __name__ == '__main__':
    sys.exit(main())
