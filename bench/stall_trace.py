"""
What the node under test was doing when a command was late: the evidence of issue #13.

``.venv/bin/python bench/stall_trace.py --node governor --rate 100 --n 3000``: one ``e2e.py``
measurement with two observers attached to the node's process for the whole run:

- ``py-spy record --idle --threads --nonblocking`` (chrometrace): every thread's Python and
  native stack over time (``--native`` with ``--native``; it pauses the process per sample);
- a ``watch`` process (this script) that reads, every millisecond, each thread's
  ``/proc/PID/task/TID/schedstat`` (time on a CPU and time runnable but waiting for one, in ns)
  and state, and the machine's steal and I/O-wait time (``/proc/stat``).

For every command whose latency exceeds ``--threshold-ms`` (a stall) it prints, over the window
from the command's stamp to its output's reception: each thread's time on a CPU and waiting for
one, the machine's steal and I/O wait, the watcher's own longest gap between samples (the whole
machine paused when it is long), and the main thread's stacks (the frames py-spy saw, longest
first). The same figures for the typical command follow, for comparison. ``--json`` prints
them as one object. Never run by the tests.
"""

import argparse
import collections
import json
import os
import signal
import subprocess
import sys
import time

import e2e
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TICK_NS = 10 ** 9 // os.sysconf('SC_CLK_TCK')


def _threads(pid: int):
    try:
        return [int(t) for t in os.listdir(f'/proc/{pid}/task')]
    except OSError:
        return []


def _read(path: str) -> str:
    try:
        with open(path, encoding='ascii') as stream:
            return stream.read()
    except OSError:
        return ''


def watch_main(args) -> int:
    """Sample the threads' schedstat and the machine's steal and I/O wait until SIGINT."""
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    names, rows = {}, []
    while not stop:
        now = time.time_ns()
        fields = _read('/proc/stat').split('\n', 1)[0].split()
        iowait, steal = (int(fields[5]), int(fields[8])) if len(fields) > 8 else (0, 0)
        threads = {}
        for tid in _threads(args.pid):
            sched = _read(f'/proc/{args.pid}/task/{tid}/schedstat').split()
            stat = _read(f'/proc/{args.pid}/task/{tid}/stat')
            if len(sched) < 2 or not stat:
                continue
            if tid not in names:
                names[tid] = _read(f'/proc/{args.pid}/task/{tid}/comm').strip()
            state = stat.rsplit(')', 1)[-1].split()[0]
            threads[tid] = (int(sched[0]), int(sched[1]), state)
        if not threads and not _threads(args.pid):
            break
        rows.append((now, iowait * TICK_NS, steal * TICK_NS, threads))
        time.sleep(0.001)
    with open(args.out, 'w', encoding='utf-8') as stream:
        json.dump({'names': {str(k): v for k, v in names.items()},
                   'rows': [[t, io, st, {str(k): v for k, v in th.items()}]
                            for t, io, st, th in rows]}, stream)
    return 0


def observers(native: bool, rate: int):
    """Return the ``attach`` callable of ``e2e.run``: py-spy and the watcher on the node."""
    def attach(pid, tmp):
        spy = [os.path.join(os.path.dirname(sys.executable), 'py-spy'), 'record', '--pid',
               str(pid), '--idle', '--threads', '--rate', str(rate), '--format', 'chrometrace',
               '-o', os.path.join(tmp, 'spy.json')]
        spy += ['--native'] if native else ['--nonblocking']
        with open(os.path.join(tmp, 'spy_start_ns'), 'w') as stream:
            stream.write(str(time.time_ns()))
        log = open(os.path.join(tmp, 'spy.log'), 'w')
        watcher = subprocess.Popen([sys.executable, os.path.abspath(__file__), 'watch', '--pid',
                                    str(pid), '--out', os.path.join(tmp, 'watch.json')])
        return [subprocess.Popen(spy, stdout=log, stderr=subprocess.STDOUT), watcher]
    return attach


def spy_timeline(path: str, start_ns: int):
    """
    Return py-spy's stacks over time: {tid: [(begin_ns, end_ns, stack)]}, outermost frame first.

    Chrometrace events are relative to py-spy's start; ``start_ns`` is the wall clock then.
    """
    with open(path, encoding='utf-8') as stream:
        events = json.load(stream)
    stacks = collections.defaultdict(list)
    since = {}
    out = collections.defaultdict(list)
    for event in events:
        tid = event['tid']
        at = start_ns + int(event['ts'] * 1000)
        if tid in since and at > since[tid] and stacks[tid]:
            out[tid].append((since[tid], at, tuple(stacks[tid])))
        since[tid] = at
        label = event['name']
        where = event['args']
        if where.get('filename'):
            label += f' ({os.path.basename(where["filename"])}'
            label += f':{where["line"]})' if where.get('line') else ')'
        if event['ph'] == 'B':
            stacks[tid].append(label)
        elif stacks[tid]:
            stacks[tid].pop()
    return out


def main_thread(timeline):
    """Return py-spy's id of the main thread (the only Python thread of a node)."""
    for tid, rows in timeline.items():
        if any('MainThread' in stack[0] for _, _, stack in rows[:200]):
            return tid
    return next(iter(timeline), None)


def window_figures(watch: dict, begin: int, end: int) -> dict:
    """Return the watcher's figures over [begin, end] [ns, wall clock]."""
    rows = [r for r in watch['rows'] if begin <= r[0] <= end]
    before = [r for r in watch['rows'] if r[0] < begin]
    if before:
        rows.insert(0, before[-1])
    if len(rows) < 2:
        return {}
    first, last = rows[0], rows[-1]
    threads = {}
    for tid, (cpu, wait, _) in last[3].items():
        if tid in first[3]:
            states = collections.Counter(r[3][tid][2] for r in rows if tid in r[3])
            threads[f'{watch["names"].get(tid, "?")} ({tid})'] = {
                'on_cpu_ms': (cpu - first[3][tid][0]) * 1e-6,
                'waiting_for_cpu_ms': (wait - first[3][tid][1]) * 1e-6,
                'states': dict(states)}
    gaps = np.diff([r[0] for r in rows]) * 1e-6
    return {'threads': threads, 'iowait_ms': (last[1] - first[1]) * 1e-6,
            'steal_ms': (last[2] - first[2]) * 1e-6,
            'watcher_longest_gap_ms': float(np.max(gaps)) if len(gaps) else None}


def main_thread_frames(timeline, tid, begin, end, top=3):
    """
    Return where the main thread spent [begin, end]: the innermost frames, longest first.

    :returns: [(innermost frame, ms, its stack innermost first)]
    """
    spent, stacks = collections.Counter(), {}
    for b, e, stack in timeline.get(tid, []):
        overlap = min(e, end) - max(b, begin)
        if overlap > 0:
            spent[stack[-1]] += overlap * 1e-6
            stacks.setdefault(stack[-1], list(reversed(stack))[:14])
    return [(label, round(ms, 1), stacks[label]) for label, ms in spent.most_common(top)]


def analyse(result: dict, threshold_ms: float) -> dict:
    """Return the figures of every stall and of the typical command."""
    tmp = result['scratch']
    with open(os.path.join(tmp, 'watch.json'), encoding='utf-8') as stream:
        watch = json.load(stream)
    timeline = {}
    spy_path = os.path.join(tmp, 'spy.json')
    if os.path.exists(spy_path):
        with open(os.path.join(tmp, 'spy_start_ns')) as stream:
            timeline = spy_timeline(spy_path, int(stream.read()))
    main_tid = min((int(t) for t in watch['names']), default=0)
    spy_main = main_thread(timeline)
    latency = result['latency_ms']
    order = np.argsort(-latency)
    stalls = []
    for k in order:
        if latency[k] <= threshold_ms:
            break
        begin, end = int(result['stamps_ns'][k]), int(result['received_ns'][k])
        stall = {'latency_ms': float(latency[k]),
                 'at_s': (begin - int(result['stamps_ns'][0])) * 1e-9}
        stall.update(window_figures(watch, begin, end))
        stall['main_thread_frames'] = main_thread_frames(timeline, spy_main, begin, end)
        stalls.append(stall)
    typical = []
    median = float(np.median(latency))
    for k in np.argsort(np.abs(latency - median))[:50]:
        typical.append(window_figures(watch, int(result['stamps_ns'][k]),
                                      int(result['received_ns'][k])))
    main_key = f'{watch["names"].get(str(main_tid), "?")} ({main_tid})'
    typical_main = [t['threads'].get(main_key, {}) for t in typical if t]
    return {'node': result['node'], 'rate_hz': result['rate_hz'], 'params': result['params'],
            **e2e.percentiles(latency), 'lost': result['lost'], 'threshold_ms': threshold_ms,
            'stalls': stalls[:20], 'stall_count': len(stalls),
            'typical_main_thread': {
                'latency_ms': median,
                'on_cpu_ms': float(np.median([t.get('on_cpu_ms', 0) for t in typical_main])),
                'waiting_for_cpu_ms': float(np.median([t.get('waiting_for_cpu_ms', 0)
                                                       for t in typical_main]))}}


def tap_windows(tmp: str) -> dict:
    """
    Return each answered command's window in the node: from the tap's reception to the output's.

    :returns: ``e2e.run``-like figures: ``stamps_ns`` (tap), ``received_ns`` (output),
        ``latency_ms`` (the node's own delay), ``lost`` (commands tapped but not answered), and
        ``tap_gap_max_ms``, the longest the tap went without a command
    """
    tap, out = (np.load(os.path.join(tmp, f'{name}.npz')) for name in ('tap', 'out'))
    arrival = dict(zip(tap['stamps'].tolist(), tap['received'].tolist()))
    answers = zip(out['stamps'].tolist(), out['received'].tolist())
    pairs = np.array([(arrival[s], r) for s, r in answers if s in arrival],
                     dtype=np.int64).reshape(-1, 2)
    return {'stamps_ns': pairs[:, 0], 'received_ns': pairs[:, 1],
            'latency_ms': (pairs[:, 1] - pairs[:, 0]) * 1e-6,
            'lost': len(arrival) - len(pairs), 'tapped': len(arrival), 'scratch': tmp,
            'tap_gap_max_ms': float(np.max(np.diff(np.sort(tap['received'])))) * 1e-6}


def replay_main(args) -> int:
    """Replay a bag into ``rate_governor`` with the observers on it; print the callback gaps."""
    bindir = os.path.dirname(sys.executable)
    config = os.path.join(e2e.REPO, 'config', 'srms_32k.yaml')
    if args.node == 'governor':
        argv = [os.path.join(bindir, 'rate_governor'), '--ros-args', '--params-file', config,
                '-p', 'use_sim_time:=true', '-p', 'stamped:=true']
        argv += sum((['-p', p] for p in args.param), [])
        topic = '/rate_governor/cmd_in'
    else:
        argv = [sys.executable, os.path.join(HERE, 'e2e.py'), 'relay']
        topic = '/relay/cmd_in'
    governor = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    tmp = e2e.tempfile.mkdtemp(prefix='rms_stall_')
    # two listeners: a tap on the commands beside the node, and one on its outputs (which carry
    # each command's stamp): the node's own share of a delay is output minus tap
    taps = {}
    for name, tapped in (('tap', topic), ('out', topic.replace('cmd_in', 'cmd_out'))):
        ready = os.path.join(tmp, f'{name}.ready')
        taps[name] = (subprocess.Popen(
            [sys.executable, os.path.join(HERE, 'e2e.py'), 'sub', '--topic', tapped, '--n',
             '100000', '--out', os.path.join(tmp, f'{name}.npz'), '--ready', ready, '--quiet',
             '3']), ready)
    while not all(os.path.exists(ready) for _, ready in taps.values()):
        time.sleep(0.05)
    watchers = observers(args.native, args.spy_rate)(governor.pid, tmp)
    replay = subprocess.Popen(
        [os.path.join(bindir, 'rms_bag_replay'), args.bag, '--rate', str(args.rate), '--clock',
         '--remap', f'/hand_controller/twist:={topic}'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    replay_output = replay.communicate()[0]
    for watcher in watchers:
        watcher.send_signal(signal.SIGINT)
        watcher.wait(30)
    for proc, _ in taps.values():
        proc.wait(60)
    e2e.interrupt(governor, 'the governor')
    if replay.returncode:
        print(replay_output, file=sys.stderr)
        return 1
    result = tap_windows(tmp)
    result.update(node=args.node, rate_hz=args.rate, params=args.param)
    figures = analyse(result, args.threshold_ms)
    figures.update(label=f'replaying at rate {args.rate:g}', bag=args.bag,
                   tapped=result['tapped'], tap_gap_max_ms=result['tap_gap_max_ms'])
    if args.json:
        print(json.dumps(figures, indent=1))
        return 0
    print(f'{args.bag} at rate {args.rate:g}, {result["tapped"]} commands at the tap (longest '
          f'gap {result["tap_gap_max_ms"]:.1f} ms); the node\'s own delay, tap to output:')
    print(report(figures))
    return 0


def _stall_text(kind: str, ms: float, stall: dict) -> str:
    lines = [f'\n{kind} of {ms:.1f} ms at {stall["at_s"]:.2f} s: steal '
             f'{stall.get("steal_ms", 0):.0f} ms, iowait {stall.get("iowait_ms", 0):.0f}'
             f' ms, watcher gap {stall.get("watcher_longest_gap_ms") or 0:.1f} ms']
    for name, t in sorted(stall.get('threads', {}).items(),
                          key=lambda kv: -kv[1]['on_cpu_ms'] - kv[1]['waiting_for_cpu_ms']):
        if t['on_cpu_ms'] + t['waiting_for_cpu_ms'] > 0.5:
            lines.append(f'  {name}: on cpu {t["on_cpu_ms"]:.1f} ms, waiting for a cpu '
                         f'{t["waiting_for_cpu_ms"]:.1f} ms, states {t["states"]}')
    for label, spent, stack in stall['main_thread_frames']:
        lines.append(f'    main thread {spent:.1f} ms in: ' + ' < '.join(stack))
    return '\n'.join(lines)


def report(figures: dict) -> str:
    """Return the figures as text."""
    where = figures.get('label') or f'at {figures["rate_hz"]:g} Hz'
    lines = [f'{figures["node"]} {where} {" ".join(figures["params"])}: '
             f'p50 {figures["p50_ms"]:.2f}, p99 {figures["p99_ms"]:.2f}, p99.9 '
             f'{figures["p999_ms"]:.2f}, max {figures["max_ms"]:.2f} ms, lost '
             f'{figures["lost"]}; {figures["stall_count"]} commands over '
             f'{figures["threshold_ms"]:g} ms',
             f'typical command: {json.dumps(figures["typical_main_thread"])}']
    for stall in figures['stalls'][:10]:
        lines.append(_stall_text('stall', stall['latency_ms'], stall))
    return '\n'.join(lines)


def main(argv=None) -> int:
    """Dispatch: ``run`` (default) or the ``watch`` role."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    sub = parser.add_subparsers(dest='role')
    w = sub.add_parser('watch')
    w.add_argument('--pid', type=int, required=True)
    w.add_argument('--out', required=True)
    r = sub.add_parser('run')
    b = sub.add_parser('replay')
    b.add_argument('--bag', default=os.path.join(e2e.REPO, 'test', 'bags', 'srms_32k_session'))
    b.add_argument('--rate', type=float, default=2.0)
    b.add_argument('--node', choices=('governor', 'relay'), default='governor')
    for p in (parser, r):
        p.add_argument('--node', choices=('governor', 'relay'), default='governor')
        p.add_argument('--rate', type=float, default=100.0)
        p.add_argument('--n', type=int, default=3000)
        p.add_argument('--depth', type=int, default=10)
    for p in (parser, r, b):
        p.add_argument('-p', '--param', action='append', default=[],
                       help='a governor parameter name:=value')
        p.add_argument('--threshold-ms', type=float, default=40.0)
        p.add_argument('--native', action='store_true', help="py-spy's native frames")
        p.add_argument('--spy-rate', type=int, default=500)
        p.add_argument('--json', action='store_true')
    args = parser.parse_args(argv)
    if args.role == 'watch':
        return watch_main(args)
    if args.role == 'replay':
        return replay_main(args)
    result = e2e.run(args.rate, args.n, args.node, depth=args.depth, raw=True,
                     params=args.param, attach=observers(args.native, args.spy_rate))
    figures = analyse(result, args.threshold_ms)
    print(json.dumps(figures, indent=1) if args.json else report(figures))
    return 0


if __name__ == '__main__':
    sys.exit(main())
