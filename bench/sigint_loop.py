"""
Start, traffic, signal, over and over: does each process exit 0 within 2 s of SIGINT or SIGTERM.

Each run starts the process under test, plays the berthing bag into it (``rms_bag_replay``,
on the bag's /clock) and sends it SIGINT or SIGTERM at a random moment: while it starts (from
the moment it catches both signals, by its ``SigCgt`` in /proc: before that the interpreter
itself is starting), while the traffic flows, or after the replay has ended (as
``test_berthing.py`` does). A process still running ``--deadline`` seconds after its signal is
a hang: its threads' stacks (``py-spy dump --native``) are saved, and it gets up to 30 s more
before it is killed. ``--load N`` runs N busy loops beside it, so that every process waits for
a CPU as on a loaded machine. Run it with ``ulimit -c unlimited`` to keep a core of a crash.

The processes under test (``--node``):

- ``governor``: ``rate_governor`` with ``config/srms_32k_berthing.yaml``, as the test runs it;
- ``relay``: ``bench/e2e.py relay``, the pass-through node of ``make bench``;
- ``sub``: ``bench/e2e.py sub``, the bench's output recorder;
- ``listener``: ``bench/soak.py listen``, the soak's output recorder;
- ``all``: the four in turn.

It prints one line per run and a summary, writes every run to ``--out`` (JSON) and exits 1
when any run hung or exited other than 0.

    .venv/bin/python bench/sigint_loop.py --runs 300 --load 2 --out /tmp/sigint.json
"""

import argparse
import json
import multiprocessing
import os
import random
import signal
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

from rms_rate_governor.ros import signals  # noqa: E402
from rms_rate_governor.ros.launch_support import replay_arguments  # noqa: E402
from rms_rate_governor.tools.demo import executable  # noqa: E402

BAG = os.path.join(REPO, 'test', 'bags', 'srms_32k_berthing')
CONFIG = os.path.join(REPO, 'config', 'srms_32k_berthing.yaml')
NODES = ('governor', 'relay', 'sub', 'listener')
# The moments of the signal: during start-up (before or while the node spins up), during the
# traffic, and after the replay has ended (its /clock stopped, as in test_berthing.py).
PHASES = ('startup', 'traffic', 'after')
GRACE = 30.0


def _argv(node: str, scratch: str):
    """Return the process under test's command line and the topic its traffic goes to."""
    py = sys.executable
    if node == 'governor':
        return ([executable('rate_governor'), '--ros-args', '--params-file', CONFIG,
                 '-p', 'use_sim_time:=true', '-p', 'stamped:=true'], '/rate_governor/cmd_in')
    if node == 'relay':
        return [py, os.path.join(HERE, 'e2e.py'), 'relay'], '/relay/cmd_in'
    if node == 'sub':
        return ([py, os.path.join(HERE, 'e2e.py'), 'sub', '--topic', '/bench/out', '--n',
                 '100000', '--out', os.path.join(scratch, 'sub.npz'), '--ready',
                 os.path.join(scratch, 'ready'), '--quiet', '600'], '/bench/out')
    return ([py, os.path.join(HERE, 'soak.py'), 'listen', '--outputs',
             os.path.join(scratch, 'out.npy'), '--diagnostics',
             os.path.join(scratch, 'diag.npy'), '--ready', os.path.join(scratch, 'ready')],
            '/rate_governor/cmd_out')


def _busy(stop):
    while not stop.is_set():
        for _ in range(100000):
            pass


def _end(replay) -> None:
    """Stop the replay (SIGINT, then a kill after 10 s) if it still runs."""
    if replay.poll() is None:
        replay.send_signal(signal.SIGINT)
        try:
            replay.wait(10)
        except subprocess.TimeoutExpired:
            replay.kill()
            replay.wait()


def one_run(k: int, node: str, phase: str, signum: int, rng: random.Random, deadline: float,
            env: dict, scratch_root: str) -> dict:
    """Start, traffic, signal; return what happened."""
    scratch = tempfile.mkdtemp(prefix=f'run{k}_', dir=scratch_root)
    argv, topic = _argv(node, scratch)
    log_path = os.path.join(scratch, f'{node}.log')
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
    replay_cmd = [executable('rms_bag_replay'),
                  *replay_arguments(BAG, '', '2.0', command_topic='/hand_controller/twist')]
    replay_cmd = [a if not a.startswith('/hand_controller/twist:=') else
                  f'/hand_controller/twist:={topic}' for a in replay_cmd]
    with open(os.path.join(scratch, 'replay.log'), 'w') as log:
        replay = subprocess.Popen(replay_cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    if phase == 'startup':
        # from the moment the process takes SIGINT and SIGTERM: before it, the interpreter is
        # starting and no program of its can answer a signal
        while not signals.takes_signals(proc.pid) and proc.poll() is None:
            time.sleep(0.001)
        wait = rng.uniform(0.0, 3.0)
    else:
        wait = rng.uniform(3.5, 7.0)
    time.sleep(wait)
    if phase == 'after':
        _end(replay)
        time.sleep(rng.uniform(0.0, 1.5))
    with open(log_path) as stream:
        # the node logs this line once it is built, just before it spins
        spinning = 'governing [' in stream.read() if node == 'governor' else None
    sent = time.monotonic()
    proc.send_signal(signum)
    hung, dump = False, ''
    try:
        proc.wait(deadline)
    except subprocess.TimeoutExpired:
        hung = True
        stacks = subprocess.run([executable('py-spy'), 'dump', '--native', '--pid',
                                 str(proc.pid)], capture_output=True, text=True, timeout=60,
                                check=False)
        dump = stacks.stdout + stacks.stderr
        try:
            proc.wait(GRACE)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    seconds = time.monotonic() - sent
    _end(replay)
    with open(log_path) as stream:
        text = stream.read()
    result = {'run': k, 'node': node, 'phase': phase, 'signal': signal.Signals(signum).name,
              'after_start_s': round(wait, 3), 'exit': proc.returncode,
              'exit_s': round(seconds, 3), 'hung': hung, 'built': spinning}
    if hung or proc.returncode != 0:
        result.update(log_tail=text[-4000:], stacks=dump, scratch=scratch)
    return result


def main(argv=None) -> int:
    """Run the loop."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--runs', type=int, default=300)
    parser.add_argument('--node', choices=NODES + ('all',), default='governor')
    parser.add_argument('--load', type=int, default=2, help='busy loops beside the runs')
    parser.add_argument('--deadline', type=float, default=2.0,
                        help='seconds from the signal to the exit')
    parser.add_argument('--phase', choices=PHASES, action='append',
                        help='only these moments (default: all three, at random)')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--out', default='')
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 60))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    stop = multiprocessing.Event()
    busy = [multiprocessing.Process(target=_busy, args=(stop,), daemon=True)
            for _ in range(args.load)]
    for p in busy:
        p.start()
    scratch_root = tempfile.mkdtemp(prefix='rms_sigint_loop_')
    results = []
    began = time.monotonic()
    try:
        for k in range(args.runs):
            node = NODES[k % len(NODES)] if args.node == 'all' else args.node
            phase = rng.choice(args.phase or PHASES)
            signum = rng.choice((signal.SIGINT, signal.SIGTERM))
            result = one_run(k, node, phase, signum, rng, args.deadline, env, scratch_root)
            result['load1'] = round(os.getloadavg()[0], 2)
            results.append(result)
            flag = 'HUNG' if result['hung'] else ('EXIT %d' % result['exit']
                                                  if result['exit'] else 'ok')
            print(f'{k:4d} {node:9s} {phase:8s} {result["signal"]:7s} '
                  f'+{result["after_start_s"]:5.2f} s  exit {result["exit_s"]:6.3f} s  '
                  f'load {result["load1"]:5.2f}  {flag}', flush=True)
            if result['hung'] or result['exit']:
                print(result.get('stacks', '') or result['log_tail'][-2000:], flush=True)
            if args.out:
                with open(args.out, 'w') as stream:
                    json.dump({'args': vars(args), 'runs': results}, stream, indent=1)
    finally:
        stop.set()
        for p in busy:
            p.join(5)
    bad = [r for r in results if r['hung'] or r['exit'] != 0]
    worst = max((r['exit_s'] for r in results), default=float('nan'))
    loads = [r['load1'] for r in results]
    print(f'{len(results)} runs in {time.monotonic() - began:.0f} s, load {min(loads):.2f} to '
          f'{max(loads):.2f}: {sum(r["hung"] for r in results)} hung, '
          f'{sum(r["exit"] != 0 for r in results)} exited non-zero; slowest exit {worst:.3f} s')
    for node in sorted({r['node'] for r in results}):
        mine = [r for r in results if r['node'] == node]
        exits = sorted(r['exit_s'] for r in mine)
        line = (f'  {node}: {len(mine)} runs, exit median {exits[len(exits) // 2]:.3f} s, '
                f'max {exits[-1]:.3f} s')
        for phase in PHASES:
            line += f', {phase} {sum(r["phase"] == phase for r in mine)}'
        if node == 'governor':
            line += f' (signalled before the node was built: {sum(not r["built"] for r in mine)})'
        print(line)
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
