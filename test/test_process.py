"""
The installed ``rate_governor`` executable as its own process, over real DDS.

A probe in the test process publishes joint states and commands and checks what the governor
publishes, including every fail-safe. Numbers are compared with the core's own result for the
same input (to 1e-9 relative): the messages carry doubles.
"""

import math
import time

from builtin_interfaces.msg import Time
from helpers import CONFIG_1, CONFIG_32K, srms_governor, start_process, stop_process, \
    venv_executable
import numpy as np
from probe import Probe
import pytest
import rclpy


def governor_args(*params):
    argv = [venv_executable('rate_governor'), '--ros-args', '--params-file', CONFIG_32K]
    for p in params:
        argv += ['-p', p]
    return argv


@pytest.fixture(scope='module')
def system():
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    proc, log = start_process(governor_args('mode:=proportional'))
    probe = Probe(ctx)
    try:
        assert probe.wait_connected(30.0), open(log).read()
        yield proc, probe, log
    finally:
        probe.destroy()
        code = stop_process(proc)
        rclpy.try_shutdown(context=ctx)
        assert code == 0, open(log).read()


def outputs_since(probe, t0):
    return [o for o in probe.outputs if o[0] >= t0]


def test_no_joint_state_gives_zero_and_error(system):
    proc, probe, log = system
    out = probe.command_and_wait([0.5, 0, 0, 0, 0, 0])
    assert out == (0.0,) * 6

    def reported():
        return any('no joint state received yet' in d[2] for d in probe.diagnostics)

    # The level (ERROR) is the start-up one's, so unless that came first the reason waits for
    # the periodic message (0.5 s), and one command's reason lasts only until its timeout
    # zero (0.25 s): commands keep it standing.
    end = time.monotonic() + 3.0
    while not reported() and time.monotonic() < end:
        probe.command([0.5, 0, 0, 0, 0, 0])
        probe.spin_for(0.04)
    assert reported()
    assert [d for d in probe.diagnostics if 'no joint state' in d[2]][-1][1] == 2  # ERROR


def test_governed_command_matches_the_core(system):
    proc, probe, log = system
    core = srms_governor(mode='proportional')
    commands = ([0.5, 0, 0, 0, 0, 0], [0, 0.2, -0.9, 0, 0, 0], [0.3, 0, 0, 0, 0, 0.4],
                [0, 0, 0, 1.0, 0, 0])
    # The core's answers first: its first step in this process can outlast command_timeout,
    # and the governor's timeout zero would then pass for the answer to the next command.
    expected = [core.step(CONFIG_1, cmd).twist for cmd in commands]
    probe.q = list(CONFIG_1)
    assert probe.wait_governing(), open(log).read()
    for cmd, twist in zip(commands, expected):
        np.testing.assert_allclose(probe.command_and_wait(cmd), twist, rtol=1e-9, atol=1e-15)


def test_non_finite_command_gives_zero(system):
    proc, probe, log = system
    probe.q = list(CONFIG_1)
    assert probe.command_and_wait([math.nan, 0, 0, 0, 0, 0]) == (0.0,) * 6
    assert probe.command_and_wait([0.5, 0, 0, 0, 0, 0])[0] > 0.0


def test_command_timeout_publishes_one_zero(system):
    proc, probe, log = system
    probe.q = list(CONFIG_1)
    t0 = time.monotonic()
    assert probe.command_and_wait([0.5, 0, 0, 0, 0, 0])[0] > 0.0
    probe.spin_for(1.0)
    after = outputs_since(probe, t0)
    assert len(after) == 2 and after[1][1] == (0.0,) * 6
    # the zero comes after command_timeout (0.25 s) plus at most a watchdog period or two
    assert 0.2 <= after[1][0] - after[0][0] <= 0.4


def command_stream(probe, seconds, cmd=(0.5, 0, 0, 0, 0, 0), period=0.04):
    """
    Publish ``cmd`` every ``period`` for ``seconds`` while spinning.

    :returns: what a failed assertion on the stream's answers should show: the longest interval
        between two of its commands or after the last (one past command_timeout, 0.25 s, ends
        in the timeout's zero) and its answers, nonzero or zero, in order
    """
    start = time.monotonic()
    end = start + seconds
    before = len(probe.outputs)
    sent = []
    while time.monotonic() < end:
        sent.append(time.monotonic())
        probe.command(cmd)
        probe.spin_for(period)
    sent.append(time.monotonic())
    gap = max(b - a for a, b in zip(sent, sent[1:]))
    answers = ''.join('+' if any(o[1]) else '0' for o in probe.outputs[before:])
    return f'{len(sent) - 1} commands, longest interval {gap:.3f} s; answers {answers}'


def first_zero_after(probe, t0):
    for t, twist, _ in probe.outputs:
        if t >= t0 and twist == (0.0,) * 6:
            return t
    return None


def test_joint_state_dropout_zeroes_within_the_timeout(system):
    proc, probe, log = system
    probe.q = list(CONFIG_1)
    stream = command_stream(probe, 0.5)
    assert probe.outputs[-1][1][0] > 0.0, stream
    probe.q = None
    t_drop = time.monotonic()
    stream = command_stream(probe, 1.0)
    t_zero = first_zero_after(probe, t_drop)
    assert t_zero is not None, stream
    print(f'joint-state dropout to zero output: {t_zero - t_drop:.3f} s')
    # joint_state_timeout 0.5 s; joint states every 0.04 s; commands every 0.04 s.
    assert 0.4 <= t_zero - t_drop <= 0.62, stream
    assert probe.outputs[-1][1] == (0.0,) * 6, stream
    probe.q = list(CONFIG_1)
    stream = command_stream(probe, 0.3)
    assert probe.outputs[-1][1][0] > 0.0, stream


@pytest.mark.parametrize('fault, logged', [
    ('missing_joint', 'lacks joints'),
    ('non_finite', 'non-finite positions'),
    ('old_stamp', 'stamp is'),
])
def test_bad_joint_states_are_dropped_and_end_in_zero(system, fault, logged):
    proc, probe, log = system
    probe.q = list(CONFIG_1)
    stream = command_stream(probe, 0.3)
    assert probe.outputs[-1][1][0] > 0.0, stream
    if fault == 'missing_joint':
        probe.names = probe.names[:5]
        probe.positions_override = list(CONFIG_1)[:5]
    elif fault == 'non_finite':
        probe.positions_override = [math.nan] + list(CONFIG_1)[1:]
    else:
        probe.stamp_offset = 1.0
    try:
        t_fault = time.monotonic()
        stream = command_stream(probe, 1.0)
        t_zero = first_zero_after(probe, t_fault)
        assert t_zero is not None and t_zero - t_fault <= 0.62, stream
        assert probe.outputs[-1][1] == (0.0,) * 6, stream
    finally:
        probe.names = list(probe.names if len(probe.names) == 6 else
                           probe.names + ['wrist_roll'])
        probe.positions_override = None
        probe.stamp_offset = 0.0
    stream = command_stream(probe, 0.3)
    assert probe.outputs[-1][1][0] > 0.0, stream
    assert proc.poll() is None
    if fault != 'old_stamp':
        with open(log) as stream:
            assert logged in stream.read()


def test_stamped_twists_and_frame_check():
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    proc, log = start_process(governor_args('stamped:=true', 'mode:=clip'))
    probe = Probe(ctx, stamped=True)
    try:
        assert probe.wait_connected(30.0), open(log).read()
        probe.q = list(CONFIG_1)
        assert probe.wait_governing(), open(log).read()
        out = probe.command_and_wait([0.01, 0, 0, 0, 0, 0])
        assert out == pytest.approx((0.01, 0, 0, 0, 0, 0), rel=1e-12)
        assert probe.outputs[-1][2].header.frame_id == 'orbiter_body'
        # a stamped command's stamp is carried to its output and its max_safe_twist
        stamp = Time(sec=1234, nanosec=5678)
        out = probe.command_and_wait([0.01, 0, 0, 0, 0, 0], stamp=stamp)
        assert probe.outputs[-1][2].header.stamp == stamp
        assert probe.wait_for(lambda: probe.limit_msgs and
                              probe.limit_msgs[-1].header.stamp == stamp, 3.0)
        assert probe.command_and_wait([0.01, 0, 0, 0, 0, 0], frame='ee_tip') == (0.0,) * 6
        assert probe.wait_for(lambda: any("command in frame 'ee_tip'" in d[2]
                                          for d in probe.diagnostics), 3.0)
    finally:
        probe.destroy()
        code = stop_process(proc)
        rclpy.try_shutdown(context=ctx)
    assert code == 0, open(log).read()


def test_command_qos_overrides_are_taken_and_checked():
    # The command topics take the standard qos_overrides parameters (depth for a 1 kHz
    # stream, say); a depth that keeps no message stops the node with the reason.
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    depth = 'qos_overrides./rate_governor/cmd_in.subscription.depth'
    # stamped: TwistStamped topics, apart from the module's Twist governor
    proc, log = start_process(governor_args(f'{depth}:=200', 'mode:=clip', 'stamped:=true'))
    probe = Probe(ctx, stamped=True)
    try:
        assert probe.wait_connected(30.0), open(log).read()
        probe.q = list(CONFIG_1)
        assert probe.wait_governing(), open(log).read()
        assert probe.command_and_wait([0.01, 0, 0, 0, 0, 0]) == \
            pytest.approx((0.01, 0, 0, 0, 0, 0), rel=1e-12)
    finally:
        probe.destroy()
        code = stop_process(proc)
        rclpy.try_shutdown(context=ctx)
    assert code == 0, open(log).read()
    bad, bad_log = start_process(governor_args(f'{depth}:=0'))
    assert bad.wait(60) == 1
    text = open(bad_log).read()
    assert 'invalid qos_overrides of a command topic' in text and 'depth must be at least 1' \
        in text, text
