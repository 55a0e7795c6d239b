"""
How ``rms_brake_sim`` campaigns scale on Dask: runs per second, the scheduler's cost, 100,000 runs.

``.venv/bin/python bench/campaign_scale.py`` (about 6 minutes on 2 busy cores):

1. the campaign ``random --n 40 --seed 1 --no-true-max`` (one braked stop per run) and
   ``random --n 10 --seed 1`` (with the true maximum: about ten stops per run, the bisection)
   made in this process, then on a ``LocalCluster`` of 1 and of 2 worker processes (one thread
   each). Each is timed from the first run submitted to the last result in hand, the cluster
   already started (its start is timed apart); a worker's first run includes its imports;
2. the scheduler's overhead per run: (a) 2,000 tasks that do nothing, submitted the way the
   campaign submits its runs (a window of a few per worker, ``as_completed``); (b) the
   campaign's wall time times its workers, less the time the runs took on the workers,
   per run;
3. what 100,000 runs cost: worker-hours (the mean run time of 1 above), the wall time on W
   workers, the case list (made before the first run: time, and memory by ``tracemalloc``)
   and the results file. ``--cases-only`` measures only the case list.

Prints the figures and, with ``--out``, writes them as JSON (with the command that wrote
them). Never run by the tests.
"""

import argparse
import json
import math
import os
import statistics
import sys
import time
import tracemalloc

from dask.distributed import LocalCluster

from rms_rate_governor.sim import campaign
from rms_rate_governor.sim.brake_sim import SimOptions
from rms_rate_governor.sim.engine import execute

HERE = os.path.dirname(os.path.abspath(__file__))


def timed_run(case):
    """Run one case on a worker; return the result and the seconds the whole run took."""
    started = time.perf_counter()
    result = campaign.run_case(case)
    return result, time.perf_counter() - started


def nothing(case):
    """Do nothing: the scheduler's own cost per task."""
    return None


def cases(n, true_max):
    """Return the campaign's cases as ``rms_brake_sim random --n n --seed 1`` makes them."""
    args = campaign.parser().parse_args(['random', '--n', str(n), '--seed', '1'] +
                                        ([] if true_max else ['--no-true-max']))
    return campaign.campaign_cases(args)[0]


def measure(tasks, workers, scheduler=None):
    """Make the runs; return wall seconds, the runs' own seconds and the results."""
    results, seconds = {}, {}

    def keep(index, value):
        results[index], seconds[index] = value

    started = time.perf_counter()
    execute(tasks, timed_run, keep, jobs=1, scheduler=scheduler,
            worker_check=campaign.package_version)
    wall = time.perf_counter() - started
    return wall, [seconds[k] for k in sorted(seconds)], [results[k] for k in sorted(results)]


def load():
    return os.getloadavg()[0]


def case_list(n=5000):
    """Return the seconds and the bytes of memory per case of ``random``'s case list."""
    started = time.perf_counter()
    campaign.with_true_parameters(campaign.random_cases(n, 1, SimOptions(), True), 1)
    seconds = (time.perf_counter() - started) / n
    tracemalloc.start()
    kept = campaign.with_true_parameters(campaign.random_cases(n // 2, 1, SimOptions(), True),
                                         1)
    size = tracemalloc.get_traced_memory()[0] / len(kept)
    tracemalloc.stop()
    print(f'the case list: {seconds * 1e3:.2f} ms and {size / 1e3:.1f} kB per case', flush=True)
    return {'case_s': seconds, 'case_bytes': size}


def derive(figures):
    """Print what 100,000 runs cost, from the measured figures; return it."""
    hundred = {}
    for workers in (1, 2):
        for name in ('true_max', 'no_true_max'):
            mean = figures[f'{name}_{workers}_workers']['mean_run_s']
            hundred[f'{name}_worker_hours_from_{workers}_workers'] = 1e5 * mean / 3600
    hundred['case_list_s'] = 1e5 * figures['case_s']
    hundred['results_file_mb'] = 1e5 * figures['line_bytes'] / 1e6
    hundred['case_list_mb'] = 1e5 * figures.get('case_bytes', math.nan) / 1e6
    hundred['scheduler_s'] = 1e5 * figures['trivial_task_2_workers_ms'] / 1e3
    for workers in (1, 2):
        true, fast = (hundred[f'{name}_worker_hours_from_{workers}_workers']
                      for name in ('true_max', 'no_true_max'))
        print(f'100,000 runs at the mean run time measured with {workers} '
              f'worker(s): {true:.0f} worker-hours with the true maximum ({true / 2:.0f} h on 2 '
              f'workers, {true / 64:.1f} h on 64), {fast:.0f} without')
    memory = f'{hundred["case_list_mb"]:.0f} MB' if math.isfinite(hundred['case_list_mb']) \
        else 'memory not measured in this file'
    print(f'100,000 runs: the case list takes {hundred["case_list_s"]:.0f} s before the first '
          f'run and {memory}, the results file about '
          f'{hundred["results_file_mb"]:.0f} MB, the scheduler '
          f'{hundred["scheduler_s"]:.0f} s of trivial-task round trips in all')
    print(f'load average (1 min) before {figures["load_before"]:.2f}, after '
          f'{figures["load_after"]:.2f}')
    figures['hundred_thousand'] = hundred
    return hundred


def main(argv=None) -> int:
    """Measure and print."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--out', help='write the figures as JSON to this file')
    parser.add_argument('--n', type=int, default=40, help='runs without the true maximum')
    parser.add_argument('--n-true-max', type=int, default=10, help='runs with it')
    parser.add_argument('--cases-only', action='store_true',
                        help='measure only the time and memory of the case list')
    parser.add_argument('--derive', metavar='FILE.json',
                        help='measure nothing: print what 100,000 runs cost from the figures '
                        'of an earlier --out')
    args = parser.parse_args(argv)
    if args.cases_only:
        case_list()
        return 0
    if args.derive:
        with open(args.derive) as stream:
            derive(json.load(stream))
        return 0
    figures = {'command': ' '.join(['bench/campaign_scale.py'] + list(
                   sys.argv[1:] if argv is None else argv)),
               'date': time.strftime('%Y-%m-%d %H:%M'), 'cpus': os.cpu_count(),
               'load_before': load()}
    sets = {'no_true_max': [(k, c) for k, c in enumerate(cases(args.n, False))],
            'true_max': [(k, c) for k, c in enumerate(cases(args.n_true_max, True))]}
    reference = {}
    for name, tasks in sets.items():
        wall, seconds, results = measure(tasks, 0)
        reference[name] = results
        figures[f'{name}_serial'] = {'runs': len(tasks), 'wall_s': wall,
                                     'runs_per_s': len(tasks) / wall,
                                     'mean_run_s': statistics.fmean(seconds)}
        print(f'{name}, in this process: {len(tasks)} runs in {wall:.1f} s, '
              f'{len(tasks) / wall:.3f} runs/s, mean run {statistics.fmean(seconds):.3f} s',
              flush=True)
    for workers in (1, 2):
        started = time.perf_counter()
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address='127.0.0.1:0') as cluster:
            startup = time.perf_counter() - started
            address = cluster.scheduler_address
            for name, tasks in sets.items():
                wall, seconds, results = measure(tasks, workers, address)
                same = all({k: v for k, v in a.items() if k != 'seconds'} ==
                           {k: v for k, v in b.items() if k != 'seconds'}
                           for a, b in zip(results, reference[name]))
                overhead = (wall * workers - sum(seconds)) / len(tasks)
                figures[f'{name}_{workers}_workers'] = {
                    'runs': len(tasks), 'wall_s': wall, 'runs_per_s': len(tasks) / wall,
                    'mean_run_s': statistics.fmean(seconds), 'idle_per_run_s': overhead,
                    'cluster_start_s': startup, 'equal_to_serial': same}
                print(f'{name}, {workers} workers: {len(tasks)} runs in {wall:.1f} s, '
                      f'{len(tasks) / wall:.3f} runs/s, mean run {statistics.fmean(seconds):.3f}'
                      f' s, wall x workers - run time = {overhead:.3f} s per run; cluster start'
                      f' {startup:.1f} s; equal to serial: {same}', flush=True)
            trivial = [(k, None) for k in range(2000)]
            begun = time.perf_counter()
            execute(trivial, nothing, lambda index, value: None, scheduler=address)
            per_task = (time.perf_counter() - begun) / len(trivial)
            figures[f'trivial_task_{workers}_workers_ms'] = per_task * 1e3
            print(f'{workers} workers: {len(trivial)} trivial tasks, {per_task * 1e3:.2f} ms '
                  'each through the scheduler', flush=True)
    figures.update(case_list())
    identity = campaign.campaign_identity(campaign.parser().parse_args(
        ['random', '--n', '100000', '--seed', '1']))
    line = len(json.dumps(dict(reference['true_max'][0], index=99999, run='random-99999',
                               campaign='0' * 16, campaign_args=identity),
                          separators=(',', ':'))) + 1
    figures['line_bytes'] = line
    figures['load_after'] = load()
    derive(figures)
    if args.out:
        with open(args.out, 'w') as stream:
            json.dump(figures, stream, indent=1)
    return 0


if __name__ == '__main__':
    sys.path.insert(0, HERE)
    sys.exit(main())
