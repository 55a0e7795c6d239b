"""
End to end over DDS: publisher -> governor (or a pass-through relay) -> subscriber, on loopback.

Four processes: this script's ``pub`` role (commands at a fixed rate, stamped with the wall
clock at publication, and joint states at 25 Hz), the node under test (``rate_governor`` with
``stamped: true``, which carries each command's stamp to its output, or ``relay``, below), and
the ``sub`` role, which records receive time minus stamp for every output. Run with ``run``:

    .venv/bin/python bench/e2e.py run --rate 100 --n 10000 --node governor

Prints one JSON object. Never run by the tests: it measures, it does not assert.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Sequence

import numpy as np

# a reachable SRMS configuration away from singularities (the paper's configuration 2)
CONFIG_2 = [-0.8378, 2.0595, -2.0595, -0.4538, -0.6807, 0.0524]
JOINTS = ['shoulder_yaw', 'shoulder_pitch', 'elbow_pitch', 'wrist_pitch', 'wrist_yaw',
          'wrist_roll']
JOINT_RATE = 25.0
HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


DEPTH = int(os.environ.get('RMS_BENCH_DEPTH', '10'))


def _qos():
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    # the governor's command QoS (node.py): reliable, keep last 10 unless overridden
    return QoSProfile(depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE)


def relay_main(args) -> int:
    """
    Run a pass-through node written like the governor, without its math.

    The same rclpy, executor and QoS, and the same traffic: it takes the joint states (keeping
    the latest positions) and each command, and publishes ``~/cmd_out`` and
    ``~/max_safe_twist``, both copies of the command with its stamp.
    """
    from rms_rate_governor.ros import signals

    return signals.run(lambda: _relay(signals), 'relay')


def _relay(signals) -> int:
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    def fill(out, stamp, frame, values):
        out.header.stamp = stamp
        out.header.frame_id = frame
        o = out.twist
        o.linear.x, o.linear.y, o.linear.z = (float(x) for x in values[:3])
        o.angular.x, o.angular.y, o.angular.z = (float(x) for x in values[3:])

    class Relay(Node):
        def __init__(self):
            super().__init__('relay')
            self.q = None
            self.pub = self.create_publisher(TwistStamped, '~/cmd_out', _qos())
            self.limit_pub = self.create_publisher(TwistStamped, '~/max_safe_twist', _qos())
            self.create_subscription(JointState, 'joint_states', self.on_joint_state,
                                     qos_profile_sensor_data)
            self.sub = self.create_subscription(TwistStamped, '~/cmd_in', self.on_command,
                                                _qos())

        def on_joint_state(self, msg):
            self.q = list(msg.position)

        def on_command(self, msg):
            t = msg.twist
            values = (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y,
                      t.angular.z)
            out = TwistStamped()
            fill(out, msg.header.stamp, msg.header.frame_id, values)
            self.pub.publish(out)
            limit = TwistStamped()
            fill(limit, msg.header.stamp, msg.header.frame_id, values)
            self.limit_pub.publish(limit)

    node = None
    try:
        signals.init()
        node = Relay()
        # SIGINT or SIGTERM ends the spin; then this thread alone tears down (as the governor)
        signals.spin(node)
    finally:
        signals.stopping()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def random_sticks(n: int) -> np.ndarray:
    """Return ``n`` random stick commands (seed 1), each axis deflected or not at random."""
    rng = np.random.default_rng(1)
    sticks = rng.uniform(-1.0, 1.0, (n, 6)) * rng.integers(0, 2, (n, 6))
    sticks[~np.any(sticks, axis=1), 0] = 0.5
    return sticks * np.array([0.1, 0.1, 0.1, 0.02, 0.02, 0.02])


def pub_main(args) -> int:
    """Publish ``n`` stamped commands at ``rate`` and joint states at 25 Hz, on a schedule."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('bench_pub')
    cmd_pub = node.create_publisher(TwistStamped, args.topic, _qos())
    js_pub = node.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
    sticks = random_sticks(args.n)

    def joint_state():
        msg = JointState()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.name = JOINTS
        msg.position = CONFIG_2
        js_pub.publish(msg)

    # joint states first, then wait for the node under test and the subscriber to match
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and (cmd_pub.get_subscription_count() < 1):
        joint_state()
        time.sleep(0.04)

    def command(stick):
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 10 ** 9)
        msg.header.frame_id = args.frame
        t = msg.twist
        t.linear.x, t.linear.y, t.linear.z = float(stick[0]), float(stick[1]), float(stick[2])
        t.angular.x, t.angular.y, t.angular.z = float(stick[3]), float(stick[4]), float(stick[5])
        cmd_pub.publish(msg)
        return msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec

    # warm-up commands (not counted) until every connection downstream has matched
    for k in range(int(args.settle * JOINT_RATE)):
        joint_state()
        command(sticks[k % args.n])
        time.sleep(1.0 / JOINT_RATE)
    time.sleep(0.5)
    period = 1.0 / args.rate
    js_every = max(1, int(round(args.rate / JOINT_RATE)))
    start = time.monotonic()
    behind = 0
    sent = np.zeros(args.n, dtype=np.int64)
    for k in range(args.n):
        due = start + k * period
        wait = due - time.monotonic()
        if wait > 0.0:
            time.sleep(wait)
        elif wait < -period:
            behind += 1
        if k % js_every == 0:
            joint_state()
        sent[k] = command(sticks[k])
    elapsed = time.monotonic() - start
    # keep joint states fresh while the last outputs drain
    for _ in range(int(args.drain * JOINT_RATE)):
        joint_state()
        time.sleep(1.0 / JOINT_RATE)
    np.save(args.stamps, sent)
    print(json.dumps({'published': args.n, 'seconds': elapsed,
                      'late_by_more_than_a_period': behind}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def sub_main(args) -> int:
    """Record (stamp, receive time) [ns] of every output until it goes quiet, or a signal."""
    from rms_rate_governor.ros import signals

    return signals.run(lambda: _sub(args, signals), 'bench sub')


def _sub(args, signals) -> int:
    import rclpy
    from geometry_msgs.msg import TwistStamped

    signals.init()
    node = rclpy.create_node('bench_sub')
    size = args.n + 1000
    stamps = np.zeros(size, dtype=np.int64)
    received = np.zeros(size, dtype=np.int64)
    count = [0]

    def on_output(msg):
        now = time.time_ns()
        k = count[0]
        if k < len(stamps):
            stamps[k] = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            received[k] = now
        count[0] = k + 1

    node.create_subscription(TwistStamped, args.topic, on_output, _qos())
    with open(args.ready, 'w') as stream:
        stream.write('ready')
    last = [time.monotonic(), 0]

    def done():
        if count[0] != last[1]:
            last[:] = time.monotonic(), count[0]
        quiet = time.monotonic() - last[0]
        return count[0] >= size or (count[0] and quiet > args.quiet) or \
            (not count[0] and quiet > 60.0)

    try:
        signals.spin(node, poll=0.1, until=done)
        k = min(count[0], len(stamps))
        np.savez(args.out, stamps=stamps[:k], received=received[:k])
    finally:
        signals.stopping()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _executable(name: str) -> str:
    path = os.path.join(os.path.dirname(sys.executable), name)
    return path if os.path.exists(path) else name


def interrupt(proc, name: str, deadline: float = 2.0) -> None:
    """
    SIGINT a process under test and check that it exits 0 within ``deadline`` seconds.

    A process that does not is killed after 10 s more, and the run fails: a bench whose node
    cannot stop cleanly measures a broken node.
    """
    proc.send_signal(2)
    try:
        proc.wait(deadline)
    except subprocess.TimeoutExpired:
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        raise RuntimeError(f'{name} (pid {proc.pid}) did not exit within {deadline:g} s of '
                           f'SIGINT (exit {proc.returncode})')
    if proc.returncode != 0:
        raise RuntimeError(f'{name} (pid {proc.pid}) exited {proc.returncode} on SIGINT')


def _rss_kb(pid: int) -> int:
    with open(f'/proc/{pid}/status', encoding='ascii') as stream:
        for line in stream:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return -1


def percentiles(latency: np.ndarray) -> dict:
    """Return p50, p99, p99.9, max and mean of latencies [ms]."""
    return {'p50_ms': float(np.percentile(latency, 50)),
            'p99_ms': float(np.percentile(latency, 99)),
            'p999_ms': float(np.percentile(latency, 99.9)), 'max_ms': float(np.max(latency)),
            'mean_ms': float(np.mean(latency))}


def analyse(stamps: np.ndarray, received: np.ndarray, published: int) -> dict:
    """Return latency percentiles [ms], lost messages and the backlog figures."""
    unique = np.unique(stamps)
    latency = (received - stamps) * 1e-6
    out = {'published': published, 'received': int(len(stamps)),
           'lost': int(published - len(unique)), 'duplicates': int(len(stamps) - len(unique))}
    if len(latency) == 0:
        return out
    out.update(percentiles(latency))
    # backlog: messages published but not yet received, at each reception; and whether the
    # latency grows from the first tenth of the run to the last
    order = np.sort(stamps)
    in_flight = np.searchsorted(order, received, side='right') - (np.arange(len(received)) + 1)
    tenth = max(1, len(latency) // 10)
    out.update(backlog_max=int(np.max(in_flight)), backlog_final=int(in_flight[-1]),
               latency_growth_ms=float(np.median(latency[-tenth:]) - np.median(latency[:tenth])))
    return out


def run(rate: float, n: int, node: str, rss_after: int = 0, depth: int = 10,
        raw: bool = False, params: Sequence[str] = (), attach=None, config: str = '') -> dict:
    """
    Run one measurement and return its figures.

    :param rss_after: when > 0, sample the node's resident memory after this many commands and
        at the end (``rss_growth_mb``)
    :param depth: history depth of the command topics, in every process (the governor through
        its ``qos_overrides`` parameters)
    :param raw: also return the latencies [ms] under ``latency_ms``, and the stamps and receive
        times [ns, wall clock] under ``stamps_ns`` and ``received_ns`` (numpy arrays)
    :param params: more ``name:=value`` parameters for the governor
    :param config: the governor's params file (default: ``config/srms_32k.yaml``)
    :param attach: called with the node's pid and the run's scratch directory once the node has
        started; returns processes (observers) that are interrupted (SIGINT) at the end
    """
    env = dict(os.environ)
    env['RMS_BENCH_DEPTH'] = str(depth)
    env.setdefault('ROS_DOMAIN_ID', str(50 + os.getpid() % 50))
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '1'
    tmp = tempfile.mkdtemp(prefix='rms_bench_')
    if node == 'governor':
        argv = [_executable('rate_governor'), '--ros-args', '--params-file',
                config or os.path.join(REPO, 'config', 'srms_32k.yaml'), '-p', 'stamped:=true',
                '-p', 'command_timeout:=5.0']
        for param in params:
            argv += ['-p', param]
        for topic, kind in (('cmd_in', 'subscription'), ('cmd_out', 'publisher')):
            argv += ['-p', f'qos_overrides./rate_governor/{topic}.{kind}.depth:={depth}']
        if os.environ.get('RMS_BENCH_PROFILE'):
            # profile the governor's process (cProfile output to that path)
            argv = [sys.executable, '-m', 'cProfile', '-o', os.environ['RMS_BENCH_PROFILE']] + argv
        topic_in, topic_out, frame = '/rate_governor/cmd_in', '/rate_governor/cmd_out', ''
    else:
        argv = [sys.executable, os.path.abspath(__file__), 'relay']
        topic_in, topic_out, frame = '/relay/cmd_in', '/relay/cmd_out', ''
    logs = {}

    def start(name, cmd):
        logs[name] = open(os.path.join(tmp, f'{name}.log'), 'w')
        return subprocess.Popen(cmd, env=env, stdout=logs[name], stderr=subprocess.STDOUT)

    ready = os.path.join(tmp, 'ready')
    out = os.path.join(tmp, 'latency.npz')
    under_test = start('node', argv)
    observers = attach(under_test.pid, tmp) if attach else []
    sub = start('sub', [sys.executable, os.path.abspath(__file__), 'sub', '--topic', topic_out,
                        '--n', str(n), '--out', out, '--ready', ready])
    while not os.path.exists(ready):
        time.sleep(0.05)
    pub_out = os.path.join(tmp, 'pub.json')
    sent = os.path.join(tmp, 'sent.npy')
    with open(pub_out, 'w') as stream:
        pub = subprocess.Popen([sys.executable, os.path.abspath(__file__), 'pub', '--topic',
                                topic_in, '--rate', str(rate), '--n', str(n), '--frame', frame,
                                '--stamps', sent],
                               env=env, stdout=stream, stderr=subprocess.STDOUT)
    rss = []
    if rss_after:
        # the publisher warms up for 2.5 s before its first counted command
        time.sleep(2.5 + rss_after / rate)
        rss.append(_rss_kb(under_test.pid))
    pub.wait()
    if rss_after:
        rss.append(_rss_kb(under_test.pid))
    sub.wait(timeout=120)
    for observer in observers:
        observer.send_signal(2)
        observer.wait(30)
    interrupt(under_test, f'the {node}')
    for stream in logs.values():
        stream.close()
    with open(pub_out, encoding='utf-8') as stream:
        published = json.loads(stream.read().strip().splitlines()[-1])
    data = np.load(out)
    # only outputs of the measured commands count (not the warm-up's, nor the node's own, such
    # as the zero it publishes when commands stop)
    counted = np.isin(data['stamps'], np.load(sent))
    result = analyse(data['stamps'][counted], data['received'][counted], n)
    result['other_outputs'] = int(np.count_nonzero(~counted))
    if raw:
        result['latency_ms'] = (data['received'][counted] - data['stamps'][counted]) * 1e-6
        result['stamps_ns'] = data['stamps'][counted]
        result['received_ns'] = data['received'][counted]
    result.update(node=node, rate_hz=rate, depth=depth, params=list(params), scratch=tmp,
                  publisher_seconds=published['seconds'],
                  publisher_late=published['late_by_more_than_a_period'])
    if rss_after:
        result.update(rss_kb=rss, rss_growth_mb=(rss[-1] - rss[0]) / 1024.0)
    return result


def main(argv=None) -> int:
    """Dispatch the roles."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    sub = parser.add_subparsers(dest='role', required=True)
    p = sub.add_parser('run')
    p.add_argument('--rate', type=float, default=100.0)
    p.add_argument('--n', type=int, default=10000)
    p.add_argument('--node', choices=('governor', 'relay'), default='governor')
    p.add_argument('--rss-after', type=int, default=0)
    p.add_argument('--depth', type=int, default=10)
    sub.add_parser('relay')
    p = sub.add_parser('pub')
    p.add_argument('--topic', required=True)
    p.add_argument('--rate', type=float, required=True)
    p.add_argument('--n', type=int, required=True)
    p.add_argument('--frame', default='')
    p.add_argument('--stamps', required=True, help='where to save the stamps sent (.npy)')
    p.add_argument('--settle', type=float, default=2.0)
    p.add_argument('--drain', type=float, default=2.0)
    p = sub.add_parser('sub')
    p.add_argument('--topic', required=True)
    p.add_argument('--n', type=int, required=True)
    p.add_argument('--out', required=True)
    p.add_argument('--ready', required=True)
    p.add_argument('--quiet', type=float, default=5.0)
    args = parser.parse_args(argv)
    if args.role == 'relay':
        return relay_main(args)
    if args.role == 'pub':
        return pub_main(args)
    if args.role == 'sub':
        return sub_main(args)
    print(json.dumps(run(args.rate, args.n, args.node, args.rss_after, args.depth)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
