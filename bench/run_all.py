"""
All the benchmarks of issue #6 in one run: ``make bench`` (about 10 minutes on 2 cores).

1. core cost per command (``core.py``), 10,000 random configurations and commands, three times;
2. end to end over DDS at 100 Hz and 1 kHz, 10,000 commands each, governor and pass-through
   relay alike (``e2e.py``): at 100 Hz in 5 alternating rounds of 2,000; 1 kHz with the
   default depth 10 and with depth 100;
3. the governor's resident memory over 100,000 commands at 1 kHz (depth 100), from the
   10,000th command to the last.

Prints a table and writes the figures as JSON (``--out``). Never run by the tests.
"""

import argparse
import json
import os
import platform
import sys
import time

import core
import e2e

# rounds of the 100 Hz comparison
ROUNDS = 5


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
    args = parser.parse_args(argv)
    started = time.monotonic()
    results = {'machine': machine()}
    for name in ('paper', 'braked_stop'):
        # three repeats (seeds 1 to 3): this VM's speed drifts by a third between minutes;
        # the figures are those of the repeat with the middle median
        repeats = sorted((core.percentile(t, 50), core.percentile(t, 99))
                         for t in (core.measure(name, args.n, seed) for seed in (1, 2, 3)))
        results[f'core_{name}_median_us'], results[f'core_{name}_p99_us'] = repeats[1]
        results[f'core_{name}_repeats'] = repeats
        print(f'core {name}: median {results[f"core_{name}_median_us"]:.1f} us, '
              f'p99 {results[f"core_{name}_p99_us"]:.1f} us (medians of the repeats '
              f'{", ".join(f"{m:.1f}" for m, _ in repeats)})', flush=True)
    runs = {}
    # 100 Hz: governor and relay alternate in rounds, so that the machine's drift (this VM's
    # latencies move by 20 % between minutes) falls on both alike
    rounds = {'governor': [], 'relay': []}
    for _ in range(ROUNDS):
        for node in rounds:
            rounds[node].append(e2e.run(100.0, args.n // ROUNDS, node, raw=True))
    for node, parts in rounds.items():
        runs[f'{node}_100hz'] = merge(parts)
        print(f'{node} 100hz: ' + summary(runs[f'{node}_100hz']), flush=True)
    # 1 kHz twice: with the default depth 10, and with depth 100 on every command topic
    # (qos_overrides for the governor), what a 1 kHz stream needs on a VM that stalls
    for rate, tag, depth in ((1000.0, '1khz_depth10', 10), (1000.0, '1khz', 100)):
        for node in ('governor', 'relay'):
            run = e2e.run(rate, args.n, node, depth=depth)
            runs[f'{node}_{tag}'] = run
            print(f'{node} {tag}: ' + summary(run), flush=True)
    memory = e2e.run(1000.0, args.rss_n, 'governor', rss_after=10000, depth=100)
    runs['governor_rss'] = memory
    print(f'governor RSS over {args.rss_n} commands: {memory["rss_kb"]} kB', flush=True)
    g100, r100 = runs['governor_100hz'], runs['relay_100hz']
    g1k = runs['governor_1khz']
    results.update(
        e2e_100hz_p50_ms=g100.get('p50_ms'), e2e_100hz_p99_ms=g100.get('p99_ms'),
        e2e_100hz_max_ms=g100.get('max_ms'), e2e_100hz_lost=g100.get('lost'),
        e2e_1khz_p50_ms=g1k.get('p50_ms'), e2e_1khz_p99_ms=g1k.get('p99_ms'),
        e2e_1khz_max_ms=g1k.get('max_ms'), e2e_1khz_lost=g1k.get('lost'),
        e2e_1khz_backlog_max=g1k.get('backlog_max'), e2e_1khz_depth=100,
        e2e_1khz_depth10_lost=runs['governor_1khz_depth10'].get('lost'),
        e2e_1khz_depth10_p99_ms=runs['governor_1khz_depth10'].get('p99_ms'),
        relay_1khz_depth10_lost=runs['relay_1khz_depth10'].get('lost'),
        e2e_1khz_latency_growth_ms=g1k.get('latency_growth_ms'),
        relay_100hz_p50_ms=r100.get('p50_ms'), relay_100hz_p99_ms=r100.get('p99_ms'),
        relay_1khz_p50_ms=runs['relay_1khz'].get('p50_ms'),
        relay_1khz_lost=runs['relay_1khz'].get('lost'),
        governor_to_relay_p50_ratio=(g100['p50_ms'] / r100['p50_ms']
                                     if g100.get('p50_ms') and r100.get('p50_ms') else None),
        rss_growth_mb=memory.get('rss_growth_mb'), runs=runs,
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
            'p50_ms': float(np.percentile(latency, 50)),
            'p99_ms': float(np.percentile(latency, 99)), 'max_ms': float(np.max(latency)),
            'mean_ms': float(np.mean(latency)),
            'backlog_max': max(p.get('backlog_max', 0) for p in parts),
            'latency_growth_ms': max(p.get('latency_growth_ms', 0.0) for p in parts),
            'p50_ms_per_round': [p.get('p50_ms') for p in parts]}


def summary(run: dict) -> str:
    """Return one line of a measurement's figures."""
    return ', '.join(f'{k} {run[k]:.3f}' if isinstance(run[k], float) else f'{k} {run[k]}'
                     for k in ('p50_ms', 'p99_ms', 'max_ms', 'lost', 'backlog_max',
                               'latency_growth_ms') if k in run)


def table(r: dict) -> str:
    """Return the performance table of docs/performance.md for the results."""
    def f(x, digits=3):
        return 'n/a' if x is None else f'{x:.{digits}f}'

    g100, r100 = r['runs']['governor_100hz'], r['runs']['relay_100hz']
    g1k, r1k = r['runs']['governor_1khz'], r['runs']['relay_1khz']
    rows = [
        '| measurement | governor | relay | target |',
        '|---|---|---|---|',
        f'| core step, paper: median / p99 [us] | {f(r["core_paper_median_us"], 1)} / '
        f'{f(r["core_paper_p99_us"], 1)} | | median <= 50 |',
        f'| core step, braked_stop: median / p99 [us] | {f(r["core_braked_stop_median_us"], 1)}'
        f' / {f(r["core_braked_stop_p99_us"], 1)} | | median <= 1000 |',
    ]
    g1k10, r1k10 = r['runs']['governor_1khz_depth10'], r['runs']['relay_1khz_depth10']
    for tag, g, rl, target in (('100 Hz', g100, r100, 'p99 <= 2 ms'),
                               ('1 kHz, depth 10', g1k10, r1k10, ''),
                               ('1 kHz, depth 100', g1k, r1k, 'no loss, no growing backlog')):
        rows.append(f'| {tag}: p50 / p99 / max [ms] | {f(g.get("p50_ms"))} / '
                    f'{f(g.get("p99_ms"))} / {f(g.get("max_ms"))} | {f(rl.get("p50_ms"))} / '
                    f'{f(rl.get("p99_ms"))} / {f(rl.get("max_ms"))} | {target} |')
        rows.append(f'| {tag}: lost of {g["published"]} / largest backlog / latency growth '
                    f'[ms] | {g.get("lost")} / {g.get("backlog_max")} / '
                    f'{f(g.get("latency_growth_ms"))} | {rl.get("lost")} / '
                    f'{rl.get("backlog_max")} / {f(rl.get("latency_growth_ms"))} | |')
    rows.append(f'| governor / relay at p50, 100 Hz | {f(r["governor_to_relay_p50_ratio"], 2)} '
                '| | <= 1.2 |')
    rows.append(f'| RSS growth over {r["runs"]["governor_rss"]["published"]} commands [MB] | '
                f'{f(r["rss_growth_mb"], 2)} | | < 1 |')
    return '\n'.join(rows)


if __name__ == '__main__':
    sys.exit(main())
