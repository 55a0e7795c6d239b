"""
All the benchmarks in one run: ``make bench`` (about 20 minutes on 2 cores).

1. core cost per command (``core.py``, thread CPU time), 10,000 random configurations and
   commands, and 10,000 of sticks held 50 commands while the arm moves, three times each;
2. end to end over DDS at 100 Hz and 1 kHz, 10,000 commands each, the governor (its default
   estimator, braked_stop), the governor with the paper's estimator (``governor_paper``) and
   the pass-through relay alike (``e2e.py``): at 100 Hz in 5 alternating rounds of 2,000;
   1 kHz with the default depth 10 and with depth 100; and 100 Hz, depth 10, with the braking
   simulator loading both cores (``_loaded``: ``rms_brake_sim random`` on 2 processes);
3. the governor's resident memory over 100,000 commands at 1 kHz (depth 100), from the
   10,000th command to the last.

Each run keeps ``p50_ms``, ``p99_ms``, ``p999_ms``, ``max_ms`` and ``lost`` (commands without
an answer: superseded or dropped by the governor, or lost on the way), and ``targets`` compares
each governor with the relay of the same run (see :func:`targets`).

Prints a table and writes the figures as JSON (``--out``). Never run by the tests.
"""

import argparse
import contextlib
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time

import core
import e2e

# rounds of the 100 Hz comparison
ROUNDS = 5
# the governor with the paper's estimator: tens of microseconds a command, so that its tail
# shows the node's machinery (rclpy, executor, timers, DDS) rather than braked_stop's compute.
# It predicts no path, so it runs on the config without the payload bay's keep-out zones.
PAPER = ('estimator:=paper',)
# the runs with targets against the relay (at 1 kHz the governor answers the newest command
# and counts the rest: no latency target there)
TARGET_RUNS = ('100hz', '100hz_loaded')
NODES = {'governor': ('governor', ()), 'governor_paper': ('governor', PAPER),
         'relay': ('relay', ())}


def config_without_zones() -> str:
    """Write ``config/srms_32k.yaml`` without its keep-out zones to a file; return its path."""
    import yaml
    from rms_rate_governor.core.params import load_yaml_parameters, ZONE_PARAMETERS

    values = load_yaml_parameters(os.path.join(e2e.REPO, 'config', 'srms_32k.yaml'))
    for name in ZONE_PARAMETERS:
        values.pop(name, None)
    path = os.path.join(tempfile.mkdtemp(prefix='rms_bench_'), 'srms_32k_no_zones.yaml')
    with open(path, 'w', encoding='utf-8') as stream:
        yaml.safe_dump({'rate_governor': {'ros__parameters': values}}, stream)
    return path


@contextlib.contextmanager
def loaded():
    """Run the braking simulator on both cores (two processes) for as long as the block lasts."""
    sim = os.path.join(os.path.dirname(sys.executable), 'rms_brake_sim')
    proc = subprocess.Popen([sim, 'random', '--n', '5000', '--no-true-max', '--jobs', '2'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        time.sleep(10.0)
        yield
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(30)


def machine() -> dict:
    """Describe this machine: CPU model and count, memory, kernel, Python, RMW."""
    model = ''
    try:
        with open('/proc/cpuinfo', encoding='ascii', errors='replace') as stream:
            for line in stream:
                if line.startswith('model name'):
                    model = line.split(':', 1)[1].strip()
                    break
        with open('/proc/meminfo', encoding='ascii') as stream:
            mem_kb = int(stream.readline().split()[1])
    except OSError:
        mem_kb = 0
    return {'cpu': model, 'cpus': os.cpu_count(), 'memory_gb': round(mem_kb / 2 ** 20, 1),
            'platform': platform.platform(), 'python': sys.version.split()[0],
            'rmw': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp (default)'),
            'date': time.strftime('%Y-%m-%d')}


def main(argv=None) -> int:
    """Run everything and write the results."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--out', default=os.path.join(os.path.dirname(__file__),
                                                      'results.json'))
    parser.add_argument('--n', type=int, default=10000, help='commands per measurement')
    parser.add_argument('--rss-n', type=int, default=100000, help='commands of the RSS run')
    parser.add_argument('--table', metavar='RESULTS',
                        help='print the table of a results file (its targets computed again) '
                             'and measure nothing')
    args = parser.parse_args(argv)
    if args.table:
        with open(args.table, encoding='utf-8') as stream:
            results = json.load(stream)
        results['targets'] = targets(results['runs'])
        print(table(results))
        return 0
    started = time.monotonic()
    results = {'machine': machine()}
    for name in ('paper', 'braked_stop'):
        for kind, measure in (('', core.measure), ('_held', core.measure_held)):
            # three repeats (seeds 1 to 3), by the thread's CPU time: this VM's speed drifts
            # by a third between minutes; the figures are those of the repeat with the middle
            # median
            repeats = sorted((core.percentile(t, 50), core.percentile(t, 99))
                             for t in (measure(name, args.n, seed, clock=time.thread_time)
                                       for seed in (1, 2, 3)))
            key = f'core_{name}{kind}'
            results[f'{key}_median_us'], results[f'{key}_p99_us'] = repeats[1]
            results[f'{key}_repeats'] = repeats
            print(f'core {name}{kind}: median {results[f"{key}_median_us"]:.1f} us, '
                  f'p99 {results[f"{key}_p99_us"]:.1f} us (medians of the repeats '
                  f'{", ".join(f"{m:.1f}" for m, _ in repeats)})', flush=True)
    runs = {}
    configs = {'governor_paper': config_without_zones()}
    # 100 Hz: the nodes alternate in rounds, so that the machine's drift (this VM's latencies
    # move by 20 % between minutes) falls on all alike
    rounds = {name: [] for name in NODES}
    for _ in range(ROUNDS):
        for name, (node, params) in NODES.items():
            rounds[name].append(e2e.run(100.0, args.n // ROUNDS, node, raw=True, params=params,
                                        config=configs.get(name, '')))
    for name, parts in rounds.items():
        runs[f'{name}_100hz'] = merge(parts)
        print(f'{name} 100hz: ' + summary(runs[f'{name}_100hz']), flush=True)
    # 1 kHz twice: with the default depth 10, and with depth 100 on every command topic
    # (qos_overrides for the governor), what a 1 kHz stream needs on a VM that stalls
    for rate, tag, depth in ((1000.0, '1khz_depth10', 10), (1000.0, '1khz', 100)):
        for name, (node, params) in NODES.items():
            run = e2e.run(rate, args.n, node, depth=depth, params=params,
                          config=configs.get(name, ''))
            runs[f'{name}_{tag}'] = run
            print(f'{name} {tag}: ' + summary(run), flush=True)
    # 100 Hz, depth 10, with the braking simulator on both cores
    with loaded():
        parts = {name: [] for name in NODES}
        for _ in range(ROUNDS):
            for name, (node, params) in NODES.items():
                parts[name].append(e2e.run(100.0, args.n // ROUNDS, node, raw=True,
                                           params=params, config=configs.get(name, '')))
    for name in NODES:
        runs[f'{name}_100hz_loaded'] = merge(parts[name])
        print(f'{name} 100hz_loaded: ' + summary(runs[f'{name}_100hz_loaded']), flush=True)
    for run in runs.values():
        run.pop('stamps_ns', None)
        run.pop('received_ns', None)
    memory = e2e.run(1000.0, args.rss_n, 'governor', rss_after=10000, depth=100)
    runs['governor_rss'] = memory
    print(f'governor RSS over {args.rss_n} commands: {memory["rss_kb"]} kB', flush=True)
    results.update(rss_growth_mb=memory.get('rss_growth_mb'), runs=runs, targets=targets(runs),
                   wall_seconds=time.monotonic() - started)
    print()
    print(table(results))
    with open(args.out, 'w', encoding='utf-8') as stream:
        json.dump(results, stream, indent=1)
        stream.write('\n')
    print(f'wrote {args.out}')
    return 0


def merge(parts) -> dict:
    """Return one measurement from rounds: percentiles of all latencies, sums of losses."""
    import numpy as np

    latency = np.concatenate([p.pop('latency_ms') for p in parts])
    return {'node': parts[0]['node'], 'rate_hz': parts[0]['rate_hz'], 'rounds': len(parts),
            'published': sum(p['published'] for p in parts),
            'received': sum(p['received'] for p in parts),
            'lost': sum(p['lost'] for p in parts),
            **e2e.percentiles(latency),
            'backlog_max': max(p.get('backlog_max', 0) for p in parts),
            'latency_growth_ms': max(p.get('latency_growth_ms', 0.0) for p in parts),
            'p50_ms_per_round': [p.get('p50_ms') for p in parts]}


def targets(runs: dict) -> dict:
    """
    Return each governor's latency and losses against the relay's in the same run.

    The targets (issue #22), at 100 Hz alone and loaded: p50 at most 1.2 times the relay's plus
    0.5 ms, p99, p99.9 at most 1.5 times the relay's, the max at most 2 times, and at most 10
    more commands of 10,000 without an answer than the relay (scaled to the run's commands).
    """
    out = {}
    for governor in ('governor', 'governor_paper'):
        for tag in TARGET_RUNS:
            g, r = runs.get(f'{governor}_{tag}'), runs.get(f'relay_{tag}')
            if not g or not r or not g.get('max_ms') or not r.get('max_ms'):
                continue
            allowed_lost = r['lost'] + 10.0 * g['published'] / 10000.0
            row = {'p50_ratio': g['p50_ms'] / r['p50_ms'],
                   'p50_target_ms': 1.2 * r['p50_ms'] + 0.5,
                   'p99_ratio': g['p99_ms'] / r['p99_ms'],
                   'p999_ratio': g['p999_ms'] / r['p999_ms'],
                   'max_ratio': g['max_ms'] / r['max_ms'],
                   'lost': g['lost'], 'relay_lost': r['lost'], 'lost_allowed': allowed_lost}
            row['met'] = bool(g['p50_ms'] <= row['p50_target_ms'] and row['p99_ratio'] <= 1.5
                              and row['p999_ratio'] <= 1.5 and row['max_ratio'] <= 2.0
                              and g['lost'] <= allowed_lost)
            out[f'{governor}_{tag}'] = row
    return out


def summary(run: dict) -> str:
    """Return one line of a measurement's figures."""
    return ', '.join(f'{k} {run[k]:.3f}' if isinstance(run[k], float) else f'{k} {run[k]}'
                     for k in ('p50_ms', 'p99_ms', 'p999_ms', 'max_ms', 'lost', 'backlog_max',
                               'latency_growth_ms') if k in run)


def table(r: dict) -> str:
    """Return the performance table of docs/performance.md for the results."""
    def f(x, digits=2):
        return 'n/a' if x is None else f'{x:.{digits}f}'

    def tail(run):
        return (f'{f(run.get("p50_ms"))} / {f(run.get("p99_ms"))} / {f(run.get("p999_ms"))} / '
                f'{f(run.get("max_ms"))} / {run.get("lost")}')

    rows = [
        'core step, thread CPU time, median / p99 [us]: paper '
        f'{f(r["core_paper_median_us"], 1)} / {f(r["core_paper_p99_us"], 1)}, held stick '
        f'{f(r.get("core_paper_held_median_us"), 1)} / {f(r.get("core_paper_held_p99_us"), 1)}; '
        f'braked_stop {f(r["core_braked_stop_median_us"], 1)} / '
        f'{f(r["core_braked_stop_p99_us"], 1)}, held stick '
        f'{f(r.get("core_braked_stop_held_median_us"), 1)} / '
        f'{f(r.get("core_braked_stop_held_p99_us"), 1)}',
        '',
        '| run | governor (braked_stop) | governor (paper) | relay |',
        '|---|---|---|---|',
    ]
    for tag, label in (('100hz', '100 Hz, depth 10'), ('1khz_depth10', '1 kHz, depth 10'),
                       ('1khz', '1 kHz, depth 100'), ('100hz_loaded', '100 Hz, depth 10, loaded')):
        cells = [tail(r['runs'][f'{name}_{tag}']) for name in NODES]
        rows.append(f'| {label}: p50 / p99 / p99.9 / max [ms] / lost | ' + ' | '.join(cells) +
                    ' |')
    rows += ['', '| against the relay of the run: p50 [ms] (<= 1.2x + 0.5) / p99, p99.9, max '
             'ratios (<= 1.5, 1.5, 2) / lost (<= relay + 10 per 10,000) | governor (braked_stop) '
             '| governor (paper) |', '|---|---|---|']
    for tag in TARGET_RUNS:
        cells = []
        for name in ('governor', 'governor_paper'):
            t = r['targets'].get(f'{name}_{tag}', {})
            g = r['runs'].get(f'{name}_{tag}', {})
            cells.append(f'{f(g.get("p50_ms"))} ({f(t.get("p50_target_ms"))}) / '
                         f'{f(t.get("p99_ratio"))}, {f(t.get("p999_ratio"))}, '
                         f'{f(t.get("max_ratio"))} / {t.get("lost")} '
                         f'({f(t.get("lost_allowed"), 0)}): '
                         f'{"met" if t.get("met") else "not met"}')
        rows.append(f'| {tag} | ' + ' | '.join(cells) + ' |')
    rows.append('')
    rows.append(f'RSS growth over {r["runs"]["governor_rss"]["published"]} commands: '
                f'{f(r["rss_growth_mb"])} MB (target < 1)')
    return '\n'.join(rows)


if __name__ == '__main__':
    sys.exit(main())
