"""
The installed ``rate_governor`` executable as its own process, over real DDS.

A probe in the test process publishes joint states and commands and checks what the governor
publishes, including every fail-safe. Numbers are compared with the core's own result for the
same input (to 1e-9 relative): the messages carry doubles.
"""

import math
import re
import signal
import time

from builtin_interfaces.msg import Time
from helpers import CONFIG_1, CONFIG_32K, srms_governor, start_process, stop_process, \
    venv_executable
import numpy as np
from probe import Probe
import pytest
import rclpy
from rms_rate_governor.ros import signals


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
    first = len(probe.outputs)
    assert probe.command_and_wait([0.5, 0, 0, 0, 0, 0])[0] > 0.0
    probe.spin_for(1.0)
    after = outputs_since(probe, t0)
    assert len(after) == 2 and after[1][1] == (0.0,) * 6
    # Judged by the node's clock, not the probe's: each output's max_safe_twist carries the
    # instant it was governed at (an unstamped Twist), and the watchdog's zero came once
    # command_timeout (0.25 s) had passed since the command was governed.
    governed, timed_out = governed_at(probe, first, 2)
    assert timed_out - governed > 0.25 - CLOCK_EPS, (governed, timed_out)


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


# Two instants of the same system clock compared as floats of epoch seconds (the node's now and
# a stamp built from the same nanoseconds): 1e-6 s covers their rounding (about 2.4e-7 s).
CLOCK_EPS = 1e-6
JOINT_STATE_TIMEOUT = 0.5
# the reasons of a joint-state zero, each with its age and what the age is counted from
STALE = (re.compile(r'joint state stamp is ([0-9.]+) s old'),
         re.compile(r'joint states stale: last received ([0-9.]+) s ago'))


def governed_at(probe, first, count=None):
    """
    Return the instants [s, the node's clock] at which outputs ``first``... were governed.

    With Twist commands each output's max_safe_twist is stamped with the instant its command
    was governed at (the watchdog's zero with the instant it fell due): the time by which the
    node judged its joint state's age. Output k and max_safe_twist k are published together.
    """
    end = len(probe.outputs) if count is None else first + count
    assert probe.wait_for(lambda: len(probe.limit_msgs) >= end, 3.0)
    return [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            for m in probe.limit_msgs[first:end]]


def assert_zeroed_for_stale_joint_states(probe, first, good_stamps, stream):
    """
    Judge every output from ``first`` on by the node's own account, not by the probe's clock.

    The node's diagnostics give the first zero's reason and the joint state's age: from them,
    the newest joint state it had (one of ``good_stamps``, the valid ones the probe published).
    Then, by the instant each output was governed at: every non-zero one used a joint state no
    older than joint_state_timeout, every zero one had none that fresh, the outputs are zero from
    the first zero on, and the last output is zero.
    """
    outputs = probe.outputs[first:]
    governed = governed_at(probe, first, len(outputs))
    nonzero = [any(o[1]) for o in outputs]
    assert False in nonzero and not nonzero[-1], stream
    k = nonzero.index(False)
    assert not any(nonzero[k:]), stream
    zeroed = governed[k]
    # the diagnostics published on the change to ERROR, at or after the zero was governed
    assert probe.wait_for(lambda: any(d[1] == 2 and d[4] >= zeroed - CLOCK_EPS
                                      for d in probe.diagnostics), 3.0), stream
    message = next(d[2] for d in probe.diagnostics if d[1] == 2 and d[4] >= zeroed - CLOCK_EPS)
    match = [m for m in (p.search(message) for p in STALE) if m]
    assert match, message
    # printed to 1 ms: 0.500 may be 0.5003, over the timeout
    age = float(match[0].group(1))
    assert age + 0.0005 > JOINT_STATE_TIMEOUT, message
    # the age is printed to 1 ms; by stamp it dates the joint state exactly, by receipt it dates
    # an instant after the joint state's publication
    since = zeroed - age
    newest = max(s for s in good_stamps if s <= since + 0.0005 + CLOCK_EPS)
    if 'stamp is' in message:
        assert abs(newest - since) <= 0.0005 + CLOCK_EPS, (message, newest, since)
    for g, moving in zip(governed, nonzero):
        fresh = g - newest <= JOINT_STATE_TIMEOUT + CLOCK_EPS
        assert fresh if moving else g - newest > JOINT_STATE_TIMEOUT - CLOCK_EPS, \
            (g - newest, moving, message, stream)
    return governed[k] - newest


def test_joint_state_dropout_zeroes_within_the_timeout(system):
    proc, probe, log = system
    probe.q = list(CONFIG_1)
    stream = command_stream(probe, 0.5)
    assert probe.outputs[-1][1][0] > 0.0, stream
    first = len(probe.outputs)
    probe.q = None
    stream = command_stream(probe, 1.0)
    age = assert_zeroed_for_stale_joint_states(probe, first, probe.joint_stamps, stream)
    print(f'joint-state dropout: zeroed at {age:.3f} s of the newest joint state (node clock)')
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
        # the valid joint states are those published before the fault (the late-stamped ones
        # are valid too, but stamped before them)
        good = list(probe.joint_stamps)
        first = len(probe.outputs)
        stream = command_stream(probe, 1.0)
        assert_zeroed_for_stale_joint_states(probe, first, good, stream)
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


@pytest.mark.parametrize('signame', ['SIGINT', 'SIGTERM'])
def test_a_signal_during_the_start_up_exits_0(signame):
    # the executable takes both signals before its imports; a signal then (here: the first
    # instant it can be taken) ends the start-up with exit 0, not a traceback or a crash
    proc, log = start_process(governor_args())
    end = time.monotonic() + 60.0
    while not signals.takes_signals(proc.pid) and proc.poll() is None and \
            time.monotonic() < end:
        time.sleep(0.001)
    proc.send_signal(getattr(signal, signame))
    try:
        code = proc.wait(60.0)
    finally:
        code = stop_process(proc)
    with open(log) as stream:
        text = stream.read()
    assert code == 0, text
    assert f'{signame} during start-up: stopping' in text, text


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
