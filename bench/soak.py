"""
The governor for 20 minutes at 100 Hz, with faults injected: ``make soak`` (about 22 minutes).

Three processes over DDS: ``rate_governor`` (the SRMS 32K configuration, stamped), this
script's ``drive`` role and its ``listen`` role. The driver publishes stick commands at 100 Hz
(stamped with the wall clock; the sticks of ``e2e.py``), joint states at 25 Hz, and injects:

- a joint-state dropout of 2 s every 60 s (the governor must answer zero meanwhile);
- a 0.5 s burst at 1 kHz every 90 s (the governor supersedes what it cannot govern);
- a parameter change every 10 s (``brake_torques`` between nominal and 0.8 x nominal).

The first 3 s warm the governor up; then the commands pause for 2 s, and only what comes after
is counted. The governor's ``~/cmd_out`` queue is 1,000 deep, so that the listener, on a busy
machine, still gets every output (the node under test is its command side).

The listener records every output (its stamp and when it came) and every /diagnostics message.
This process samples the governor's resident memory and open file descriptors every 5 s.

Per minute it reports the latency percentiles of the answered commands, the commands sent,
answered, superseded and dropped (the node's counts on /diagnostics), and **lost**: commands
without an answer that the node did not count either, outside the injected dropouts. It
writes ``soak.json`` and ``soak.png`` to ``--out`` and exits 1 when a command was lost or the
memory or descriptors grew (over the last ``--minutes`` minus 2: RSS by more than 1 MB, or any
descriptor). Never run by the tests.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import e2e
import numpy as np

RATE = 100.0
BURST_RATE = 1000.0
JOINT_RATE = 25.0
DROPOUT_EVERY, DROPOUT_FOR = 60.0, 2.0
BURST_EVERY, BURST_FOR = 90.0, 0.5
CHANGE_EVERY = 10.0
BRAKES = [805.0, 805.0, 565.0, 281.0, 281.0, 281.0]
TOPIC_IN, TOPIC_OUT = '/rate_governor/cmd_in', '/rate_governor/cmd_out'


# the first 3 s warm the governor up and are not counted; the commands stop for 2 s then, so
# that the node's counts at 5 s are those of the warm-up alone
WARM_UP, COUNTED_FROM = 3.0, 5.0


def _phase(t: float, every: float, length: float) -> bool:
    return t > COUNTED_FROM and (t % every) < length


def drive_main(args) -> int:
    """Publish the commands and joint states, inject the faults, change the parameters."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('soak_driver')
    cmd_pub = node.create_publisher(TwistStamped, TOPIC_IN, e2e._qos())
    js_pub = node.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
    params = AsyncParameterClient(node, 'rate_governor')
    sticks = e2e.random_sticks(4096)

    def joint_state():
        msg = JointState()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.name = e2e.JOINTS
        msg.position = e2e.CONFIG_2
        js_pub.publish(msg)

    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and (cmd_pub.get_subscription_count() < 1 or
                                           not params.services_are_ready()):
        joint_state()
        rclpy.spin_once(node, timeout_sec=0.04)
    sent = []
    start = time.monotonic()
    next_cmd = next_js = start
    next_change, change = start + CHANGE_EVERY, 0
    k = 0
    while True:
        now = time.monotonic()
        t = now - start
        if t >= args.seconds:
            break
        if now >= next_js:
            if not _phase(t, DROPOUT_EVERY, DROPOUT_FOR):
                joint_state()
            next_js += 1.0 / JOINT_RATE
        if now >= next_change:
            change += 1
            scale = 0.8 if change % 2 else 1.0
            params.set_parameters([Parameter('brake_torques', value=[scale * b for b in BRAKES])])
            next_change += CHANGE_EVERY
        if WARM_UP <= t < COUNTED_FROM:
            next_cmd = start + COUNTED_FROM
        elif now >= next_cmd:
            msg = TwistStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 10 ** 9)
            stick = sticks[k % len(sticks)]
            tw = msg.twist
            tw.linear.x, tw.linear.y, tw.linear.z = (float(x) for x in stick[:3])
            tw.angular.x, tw.angular.y, tw.angular.z = (float(x) for x in stick[3:])
            cmd_pub.publish(msg)
            sent.append((msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec,
                         int(t * 1e6)))
            k += 1
            burst = _phase(t, BURST_EVERY, BURST_FOR)
            next_cmd += 1.0 / (BURST_RATE if burst else RATE)
            if next_cmd < now - 0.1:
                next_cmd = now
        rclpy.spin_once(node, timeout_sec=max(0.0, min(next_cmd, next_js) - time.monotonic()))
    # (stamp [ns], time since the start [us])
    np.save(args.stamps, np.array(sent, dtype=np.int64).reshape(-1, 2))
    # joint states while the last outputs drain
    for _ in range(int(2 * JOINT_RATE)):
        joint_state()
        time.sleep(1.0 / JOINT_RATE)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def listen_main(args) -> int:
    """Record (stamp, receive time) of every output and the node's counts on /diagnostics."""
    from rms_rate_governor.ros import signals

    return signals.run(lambda: _listen(args, signals), 'soak listener')


def _listen(args, signals) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    signals.init()
    node = rclpy.create_node('soak_listener')
    # the instrument keeps every output (a deep queue), whatever the node under test does
    outputs, diagnostics = [], []
    node.create_subscription(TwistStamped, TOPIC_OUT, lambda m: outputs.append(
        (m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec, time.time_ns())),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def on_diag(msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if 'commands_superseded' in values:
                diagnostics.append((time.time_ns(), int(values['commands']),
                                    int(values['commands_superseded']),
                                    int(values.get('commands_dropped', 0))))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    with open(args.ready, 'w') as stream:
        stream.write('ready')
    try:
        # until SIGINT (the soak's end) or SIGTERM; then this thread alone tears down
        signals.spin(node, poll=0.1)
        np.save(args.outputs, np.array(outputs, dtype=np.int64).reshape(-1, 2))
        np.save(args.diagnostics, np.array(diagnostics, dtype=np.int64).reshape(-1, 4))
    finally:
        signals.stopping()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _resources(pid: int):
    rss = -1
    with open(f'/proc/{pid}/status', encoding='ascii') as stream:
        for line in stream:
            if line.startswith('VmRSS:'):
                rss = int(line.split()[1])
    return rss / 1024.0, len(os.listdir(f'/proc/{pid}/fd'))


def analyse(sent, outputs, diagnostics, samples, seconds: float) -> dict:
    """Return the soak's figures per minute and in all."""
    start_ns = sent[0, 0]
    counted = sent[:, 1] * 1e-6 >= COUNTED_FROM
    stamps, at = sent[counted, 0], sent[counted, 1] * 1e-6
    answer = dict(zip(outputs[:, 0].tolist(), outputs[:, 1].tolist()))
    answered = np.array([s in answer for s in stamps.tolist()])
    latency = np.array([(answer[s] - s) * 1e-6 if s in answer else np.nan
                        for s in stamps.tolist()])
    dropout = np.array([_phase(t, DROPOUT_EVERY, DROPOUT_FOR) for t in at])
    burst = np.array([_phase(t, BURST_EVERY, BURST_FOR) for t in at])
    # the node's counts since the warm-up: its last /diagnostics minus its last before 5 s
    base = diagnostics[diagnostics[:, 0] < start_ns + int(COUNTED_FROM * 1e9)]
    base = base[-1] if len(base) else np.zeros(4, dtype=np.int64)
    counts = diagnostics[-1] - base if len(diagnostics) else np.zeros(4, dtype=np.int64)
    superseded, dropped = int(counts[2]), int(counts[3])
    unanswered = int(np.count_nonzero(~answered))
    minutes = []
    for m in range(int(np.ceil(seconds / 60.0))):
        inside = (at >= 60.0 * m) & (at < 60.0 * (m + 1))
        lat = latency[inside & answered]
        row = {'minute': m + 1, 'sent': int(np.count_nonzero(inside)),
               'answered': int(np.count_nonzero(inside & answered)),
               'unanswered_outside_bursts': int(np.count_nonzero(inside & ~answered & ~burst))}
        if len(lat):
            row.update(e2e.percentiles(lat))
        # the node's counts at the minute's end, from /diagnostics
        upto = diagnostics[diagnostics[:, 0] <= start_ns + int(60e9 * (m + 1))] \
            if len(diagnostics) else diagnostics
        if len(upto):
            row.update(superseded_total=int(upto[-1][2] - base[2]),
                       dropped_total=int(upto[-1][3] - base[3]))
        in_minute = [s for s in samples if 60.0 * m <= s[0] < 60.0 * (m + 1)]
        if in_minute:
            row.update(rss_mb=in_minute[-1][1], fds=in_minute[-1][2])
        minutes.append(row)
    late = [s for s in samples if s[0] >= 120.0]
    rss_growth = late[-1][1] - late[0][1] if len(late) > 1 else None
    fd_growth = late[-1][2] - late[0][2] if len(late) > 1 else None
    # lost: without an answer and not counted by the node (superseded or dropped); the node
    # counts every command it received, so lost = unanswered - superseded - dropped
    lost = unanswered - superseded - dropped
    result = {
        'seconds': seconds, 'sent': int(len(stamps)), 'answered': int(np.count_nonzero(answered)),
        'unanswered': unanswered, 'superseded': superseded, 'dropped': dropped, 'lost': lost,
        'unanswered_in_bursts': int(np.count_nonzero(~answered & burst)),
        'unanswered_in_dropouts': int(np.count_nonzero(~answered & dropout)),
        'unanswered_elsewhere': int(np.count_nonzero(~answered & ~burst & ~dropout)),
        'latency': e2e.percentiles(latency[answered]) if np.any(answered) else {},
        'slowest': [{'t_s': float(at[i]), 'latency_ms': float(latency[i])}
                    for i in np.argsort(-np.nan_to_num(latency, nan=-1.0))[:10]],
        'rss_growth_mb_after_2_min': rss_growth, 'fd_growth_after_2_min': fd_growth,
        'minutes': minutes,
        'resources': [{'t_s': t, 'rss_mb': r, 'fds': f} for t, r, f in samples]}
    result['passed'] = bool(lost == 0 and rss_growth is not None and rss_growth <= 1.0 and
                            fd_growth == 0)
    return result


def plot(result: dict, path: str) -> None:
    """Draw latency per minute, the unanswered commands, memory and descriptors over time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    rows = [m for m in result['minutes'] if 'p50_ms' in m]
    x = [m['minute'] for m in rows]
    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=False)
    for key, label in (('p50_ms', 'p50'), ('p99_ms', 'p99'), ('p999_ms', 'p99.9'),
                       ('max_ms', 'max')):
        axes[0].plot(x, [m[key] for m in rows], marker='o', label=label)
    axes[0].set_ylabel('latency [ms]')
    axes[0].set_yscale('log')
    axes[0].legend(ncol=4)
    axes[0].set_title(f'rate_governor soak: {result["sent"]} commands, {result["lost"]} lost')
    axes[1].bar(x, [m['sent'] - m['answered'] for m in result['minutes'] if 'p50_ms' in m],
                label='unanswered (bursts and dropouts included)')
    axes[1].plot(x, [m['unanswered_outside_bursts'] for m in rows], 'k.-',
                 label='unanswered outside the bursts')
    axes[1].set_ylabel('commands per minute')
    axes[1].legend()
    t = [r['t_s'] / 60.0 for r in result['resources']]
    axes[2].plot(t, [r['rss_mb'] for r in result['resources']])
    axes[2].set_ylabel('resident memory [MB]')
    axes[3].plot(t, [r['fds'] for r in result['resources']])
    axes[3].set_ylabel('open file descriptors')
    for ax in axes:
        ax.set_xlabel('minute')
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main(argv=None) -> int:
    """Run the soak (default), or one of its roles."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    sub = parser.add_subparsers(dest='role')
    d = sub.add_parser('drive')
    d.add_argument('--seconds', type=float, required=True)
    d.add_argument('--stamps', required=True)
    s = sub.add_parser('listen')
    for name in ('--outputs', '--diagnostics', '--ready'):
        s.add_argument(name, required=True)
    parser.add_argument('--minutes', type=float, default=20.0)
    parser.add_argument('--out', default=os.path.join(e2e.HERE, 'soak'))
    parser.add_argument('-p', '--param', action='append', default=[],
                        help='a governor parameter name:=value')
    args = parser.parse_args(argv)
    if args.role == 'drive':
        return drive_main(args)
    if args.role == 'listen':
        return listen_main(args)
    os.makedirs(args.out, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix='rms_soak_')
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(50 + os.getpid() % 50))
    me = [sys.executable, os.path.abspath(__file__)]
    # the outputs' queue deep enough that the listener, the instrument, gets every one of them
    # on a busy machine (keep-last 10 would drop those it has not acknowledged yet)
    argv = [e2e._executable('rate_governor'), '--ros-args', '--params-file',
            os.path.join(e2e.REPO, 'config', 'srms_32k.yaml'), '-p', 'stamped:=true', '-p',
            'qos_overrides./rate_governor/cmd_out.publisher.depth:=1000',
            # the soak changes the brakes while it runs
            '-p', 'tuning:=open']
    for param in args.param:
        argv += ['-p', param]
    log = open(os.path.join(tmp, 'governor.log'), 'w')
    governor = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
    paths = {k: os.path.join(tmp, f'{k}.npy') for k in ('outputs', 'diagnostics', 'stamps')}
    ready = os.path.join(tmp, 'ready')
    listener = subprocess.Popen(me + ['listen', '--outputs', paths['outputs'], '--diagnostics',
                                      paths['diagnostics'], '--ready', ready], env=env)
    while not os.path.exists(ready):
        time.sleep(0.05)
    seconds = args.minutes * 60.0
    driver = subprocess.Popen(me + ['drive', '--seconds', str(seconds), '--stamps',
                                    paths['stamps']], env=env)
    started = time.monotonic()
    samples = []
    while driver.poll() is None:
        samples.append((time.monotonic() - started, *_resources(governor.pid)))
        remaining = seconds - samples[-1][0]
        if samples[-1][0] % 60.0 < 5.0:
            print(f'soak: {samples[-1][0] / 60.0:.0f} of {args.minutes:g} min, RSS '
                  f'{samples[-1][1]:.1f} MB, {samples[-1][2]} descriptors', flush=True)
        time.sleep(min(5.0, max(0.5, remaining)))
    time.sleep(2.0)
    e2e.interrupt(listener, 'the listener')
    e2e.interrupt(governor, 'the governor')
    log.close()
    if driver.returncode:
        print('soak: the driver failed', file=sys.stderr)
        return 2
    result = analyse(np.load(paths['stamps']), np.load(paths['outputs']),
                     np.load(paths['diagnostics']), samples, seconds)
    result.update(governor_params=args.param, date=time.strftime('%Y-%m-%d %H:%M'))
    with open(os.path.join(args.out, 'soak.json'), 'w', encoding='utf-8') as stream:
        json.dump(result, stream, indent=1)
        stream.write('\n')
    plot(result, os.path.join(args.out, 'soak.png'))
    lat = result['latency']
    print(f'soak: {result["sent"]} commands in {args.minutes:g} min; answered '
          f'{result["answered"]}, superseded {result["superseded"]}, dropped '
          f'{result["dropped"]}, lost {result["lost"]}; without an answer: '
          f'{result["unanswered_in_bursts"]} in bursts, {result["unanswered_in_dropouts"]} in '
          f'dropouts, {result["unanswered_elsewhere"]} elsewhere; latency p50 '
          f'{lat.get("p50_ms", float("nan")):.2f}, p99.9 {lat.get("p999_ms", float("nan")):.2f}'
          f', max {lat.get("max_ms", float("nan")):.2f} ms; after minute 2 RSS grew '
          f'{result["rss_growth_mb_after_2_min"]:.2f} MB, descriptors '
          f'{result["fd_growth_after_2_min"]:+d}; {"passed" if result["passed"] else "FAILED"}'
          f' (wrote {args.out}/soak.json, soak.png)')
    return 0 if result['passed'] else 1


if __name__ == '__main__':
    sys.exit(main())
