"""
Core cost per command: the full Governor.step (Jacobian, estimator, mode) on random commands.

Prints a table and one JSON object. Usage: ``.venv/bin/python bench/core.py [--n 10000]``.
Never run by the tests: it measures, it does not assert.
"""

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from rms_rate_governor.core.governor import build_governor
from rms_rate_governor.core.params import build_config, load_yaml_parameters, without_zones
from rms_rate_governor.core.resources import data_path


def random_configurations(arm, rng, n, margin=0.1, min_sigma=0.05):
    """Return ``n`` configurations inside the limits and away from singularities."""
    lower = np.where(np.isfinite(arm.lower), arm.lower, -np.pi) + margin
    upper = np.where(np.isfinite(arm.upper), arm.upper, np.pi) - margin
    out = []
    while len(out) < n:
        q = rng.uniform(lower, upper)
        if np.linalg.svd(arm.state(q).jacobian, compute_uv=False)[-1] > min_sigma:
            out.append(q)
    return out


def measure(estimator, n, seed, zones=True, clock=time.perf_counter):
    """
    Return the per-command times [us] of ``n`` steps with random q and commands.

    :param zones: keep the bundled file's keep-out zones (the payload bay; braked_stop only)
    :param clock: the clock read around each step (wall time by default)
    """
    values = load_yaml_parameters(data_path('config', 'srms_32k.yaml'))
    values.update(estimator=estimator, mode='proportional')
    if estimator == 'paper' or not zones:
        values = without_zones(values)
    governor = build_governor(build_config(values))
    rng = np.random.default_rng(seed)
    qs = random_configurations(governor.arm, rng, n)
    commands = rng.uniform(-1.0, 1.0, (n, 6)) * rng.integers(0, 2, (n, 6))
    commands[~np.any(commands, axis=1), 0] = 0.5
    governor.step(qs[0], commands[0])
    times = np.empty(n)
    for k in range(n):
        start = clock()
        governor.step(qs[k], commands[k])
        times[k] = clock() - start
    return times * 1e6


def percentile(times, q):
    """Return the ``q``-th percentile of the times [us]."""
    return float(np.percentile(times, q))


def main(argv=None):
    """Run the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--n', type=int, default=10000)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--estimators', nargs='+', default=['paper', 'braked_stop'])
    parser.add_argument('--no-zones', action='store_true',
                        help="clear the bundled file's keep-out zones")
    parser.add_argument('--thread-time', action='store_true',
                        help="time the steps by the thread's CPU time, not the wall clock (on "
                             'a shared machine, waits for a core are then not counted)')
    args = parser.parse_args(argv)
    result = {'machine': {'platform': platform.platform(), 'python': sys.version.split()[0],
                          'cpus': os.cpu_count()}, 'n': args.n}
    print(f'{"estimator":<12}{"median us":>12}{"p99 us":>12}{"mean us":>12}')
    for name in args.estimators:
        t = measure(name, args.n, args.seed, not args.no_zones,
                    time.thread_time if args.thread_time else time.perf_counter)
        result[f'core_{name}_median_us'] = float(np.median(t))
        result[f'core_{name}_p99_us'] = float(np.percentile(t, 99))
        print(f'{name:<12}{np.median(t):>12.1f}{np.percentile(t, 99):>12.1f}{np.mean(t):>12.1f}')
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
