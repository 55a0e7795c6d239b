"""
Bag replays through the governor, with the processes started directly.

The same scenarios as ``test_replay_launch.py`` (which needs launch_testing): ``rate_governor``
and ``rms_bag_replay`` run as separate processes over DDS, the governor on the bag's time, and
the assertions are made from the recorded bag.
"""

import os
import re
import subprocess
import time

from helpers import checksum_by_hand, CONFIG_32K, REPO, srms_governor, start_process, \
    stop_process, venv_executable
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from replay_checks import change_effect, diagnostics_stamped, diagnostics_values, matches, \
    mode_law_violations, pairs, recomputed_safe
from rms_rate_governor.bags import generate as bag_gen
from rms_rate_governor.bags.report import analyse, command_pairs, load
from rms_rate_governor.bags.report import main as report_main
from rms_rate_governor.core.governor import build_governor, urdf_text
from rms_rate_governor.core.params import build_config, load_yaml_parameters
from rms_rate_governor.core.safety import files_checksum, safety_checksum
from rms_rate_governor.ros.launch_support import replay_arguments
from rosgraph_msgs.msg import Clock

BAGS = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'bags')
SESSION = os.path.join(BAGS, 'srms_32k_session')
FAULTS = os.path.join(BAGS, 'faults')
SSRMS_SESSION = os.path.join(BAGS, 'ssrms_20t_session')
# The mid-run change: at this bag time the brakes become four times stronger (2x the speed).
CHANGE_AT = 30.0
BRAKES = [805.0, 805.0, 565.0, 281.0, 281.0, 281.0]


def governor_argv(*params, config=CONFIG_32K):
    argv = [venv_executable('rate_governor'), '--ros-args', '--params-file', config,
            '-p', 'use_sim_time:=true', '-p', 'stamped:=true']
    for item in params:
        argv += ['-p', item]
    return argv


def replay_argv(bag, output, rate):
    return [venv_executable('rms_bag_replay'), *replay_arguments(bag, output, str(rate))]


def run(bag, output, rate, params=(), during=None, config=CONFIG_32K):
    """Run governor + replay; call ``during(governor_proc)`` while the replay plays."""
    governor, gov_log = start_process(governor_argv(*params, config=config))
    replay, replay_log = start_process(replay_argv(bag, output, rate))
    try:
        if during:
            during(governor)
        replay.wait(timeout=240)
    finally:
        if replay.poll() is None:
            replay.kill()
        code = stop_process(governor)
    with open(gov_log) as stream:
        gov_text = stream.read()
    with open(replay_log) as stream:
        replay_text = stream.read()
    assert replay.returncode == 0, replay_text
    assert code == 0, gov_text
    data = load(output)
    data['path'] = output
    return data, gov_text


def assert_accounted(data, commands):
    """
    Assert that the run played ``commands`` and that each one without an answer was counted.

    While a step runs (braked_stop: 5 to 20 ms; longer when the process waits for a CPU, as it
    does on this 2-core VM while other processes run: bench/stall_trace.py) the commands queue
    up; the governor answers the newest and counts the others as superseded, and a queue that
    fills up (depth 10, the default) drops its oldest, which the node counts from the gaps in
    the replay's sequence numbers. So the commands without an answer must be exactly those two
    counts, none lost unaccounted. On failure, the bag times of the commands without an answer
    say when it happened.

    :returns: ``(unanswered, superseded, dropped)``: the indices of the commands without an
        answer, and the node's two counts at the end of the run
    """
    answered = {i for i, _ in command_pairs(data)}
    t_in = data['cmd_in_t']
    unanswered = [i for i in range(len(t_in)) if i not in answered]
    final = diagnostics_values(data['path'])[-1][1]
    superseded, dropped = int(final['commands_superseded']), int(final['commands_dropped'])
    assert len(t_in) == commands
    assert int(final['commands']) + dropped == commands, final
    assert superseded + dropped == len(unanswered), \
        (superseded, dropped, [round(float(t_in[i]), 3) for i in unanswered][:20])
    return unanswered, superseded, dropped


def change_brakes_at(bag_time):
    """Return a ``during`` hook: at ``bag_time`` on /clock, make the brakes 4x stronger."""
    def hook(governor):
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node('replay_test_parameters', context=ctx)
        latest = []
        node.create_subscription(Clock, '/clock', lambda m: latest.append(
            m.clock.sec + m.clock.nanosec * 1e-9), 10)
        client = AsyncParameterClient(node, 'rate_governor')
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        target = bag_gen.T0_NS * 1e-9 + bag_time
        try:
            deadline = time.monotonic() + 120
            while not (latest and latest[-1] >= target) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
            assert latest and latest[-1] >= target, 'the bag clock never reached the change'
            assert client.wait_for_services(10.0)
            future = client.set_parameters([Parameter('brake_torques',
                                                      value=[4.0 * b for b in BRAKES])])
            executor.spin_until_future_complete(future, timeout_sec=10.0)
            assert future.result().results[0].successful
            hook.changed_at = latest[-1] - bag_gen.T0_NS * 1e-9
        finally:
            executor.remove_node(node)
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    return hook


@pytest.fixture(scope='module')
def session_full(tmp_path_factory):
    hook = change_brakes_at(CHANGE_AT)
    data, log = run(SESSION, str(tmp_path_factory.mktemp('rec') / 'session_full'), 2.0,
                    params=('tuning:=open',), during=hook)
    return data, analyse(data), hook.changed_at


def test_session_full_deflection_never_above_the_safe_speed(session_full):
    data, report, _ = session_full
    assert report['above_safe'] == 0
    # every command is answered, superseded or dropped, and the node accounts for each
    unanswered, superseded, dropped = assert_accounted(data, 1525)
    answered = {i for i, _ in command_pairs(data)}
    t_in = data['cmd_in_t']
    # each unanswered command was followed by an answered one: the node supersedes a command
    # only by a newer one that it governs (how soon depends on the CPU the process gets)
    late = [round(float(t_in[i]), 3) for i in unanswered
            if not any(j in answered for j in range(i + 1, len(t_in)))]
    assert not late, late[:20]
    print(f'session: {len(unanswered)} of 1525 unanswered ({superseded} superseded, '
          f'{dropped} dropped)')
    # the answers, plus one zero at the command timeout after the last
    assert report['outputs'] - (1525 - len(unanswered)) in (0, 1)
    assert report['limits'] == report['outputs']
    assert report['duration_s'] >= 60.0


def single_stick_commands(data):
    """Count the finite commands with one stick deflected (the law's checked commands)."""
    return sum(1 for c in data['cmd_in'] if np.all(np.isfinite(c)) and
               (np.any(c[:3]) != np.any(c[3:])))


def test_session_full_deflection_law(session_full):
    # The law is checked on every answered single-stick command. How many are answered depends
    # on how many the governor supersedes, which depends on the machine's load (on a fresh
    # clone of a busy 2-core VM, 817 of the session's single-stick commands); at least half.
    data, _, _ = session_full
    bad, checked = mode_law_violations(data, srms_governor(mode='full_deflection'))
    assert single_stick_commands(data) > 1000
    assert checked >= single_stick_commands(data) // 2 and not bad, bad[:3]


def test_parameter_change_mid_run_takes_effect(session_full):
    data, _, changed_at = session_full
    assert abs(changed_at - CHANGE_AT) < 0.2
    early, late, wrong = change_effect(
        data, srms_governor(), srms_governor(brake_torques=[4.0 * b for b in BRAKES]),
        changed_at, bag_gen.T0_NS)
    assert not wrong, wrong[:3]
    assert early > 200 and late > 200


def test_the_bag_records_which_limits_governed_each_command(session_full, tmp_path):
    # ~/safety_config, latched: the configuration at the start, written at the bag's first
    # instant although published before the recording began, and the one after the change
    data, _, changed_at = session_full
    configs = data['safety_config']
    stronger = load_yaml_parameters(CONFIG_32K)
    stronger['brake_torques'] = [4.0 * b for b in BRAKES]
    cfg = build_config(stronger)
    assert [c[1] for c in configs] == [checksum_by_hand(CONFIG_32K),
                                       safety_checksum(cfg, urdf_text(cfg))]
    assert configs[0][0] == 0.0 and abs(configs[1][0] - changed_at) < 0.5
    # each message is a params file with its own digest
    for k, (_, checksum, text) in enumerate(configs):
        (tmp_path / f'{k}.yaml').write_text(text)
        assert files_checksum([str(tmp_path / f'{k}.yaml')]) == checksum
    assert report_main([data['path'], '--config', CONFIG_32K]) == 0


@pytest.fixture(scope='module')
def session_proportional(tmp_path_factory):
    data, _ = run(SESSION, str(tmp_path_factory.mktemp('rec') / 'session_prop'), 2.0,
                  params=('mode:=proportional',))
    return data, analyse(data)


def test_session_proportional(session_proportional):
    data, report = session_proportional
    assert report['above_safe'] == 0
    bad, checked = mode_law_violations(data, srms_governor(mode='proportional'))
    assert checked >= single_stick_commands(data) // 2 and not bad, bad[:3]
    # the published safe speed is the core's, recomputed from the recorded joint states
    safe = recomputed_safe(data, srms_governor())
    published = np.linalg.norm(data['max_safe'], axis=1)
    checked = [(p, s) for p, s in zip(published, safe) if s]
    assert len(checked) > 900
    assert all(matches(p, s) for p, s in checked)


def test_ssrms_session_never_above_the_safe_speed(tmp_path):
    # Canadarm2 with 20 t, seven joints: the node over DDS with the bundled config, replayed at
    # twice real time; the published safe speed is the core's for the recorded joint states
    config = os.path.join(REPO, 'config', 'ssrms_20t.yaml')
    data, log = run(SSRMS_SESSION, str(tmp_path / 'ssrms'), 2.0, config=config)
    report = analyse(data)
    assert report['above_safe'] == 0
    assert report['outputs'] > 700 and report['duration_s'] >= 60.0
    governor = build_governor(build_config(load_yaml_parameters(config)))
    safe = recomputed_safe(data, governor)
    published = np.linalg.norm(data['max_safe'], axis=1)
    checked = [(p, s) for p, s in zip(published, safe) if s]
    assert len(checked) > 700
    assert all(matches(p, s) for p, s in checked)
    # the arm moved under the governed output, and the output was not all capped
    moving = [o for o in data['cmd_out'] if np.any(o)]
    assert len(moving) > 700


@pytest.fixture(scope='module')
def faults(tmp_path_factory):
    data, log = run(FAULTS, str(tmp_path_factory.mktemp('rec') / 'faults'), 1.0)
    return data, analyse(data), log


def bag_time(data, t):
    return t + (data['start_ns'] - bag_gen.T0_NS) * 1e-9


# the node's and the bag's instants [s], compared as floats of the same nanoseconds
CLOCK_EPS = 1e-6
JOINT_STATE_TIMEOUT = 0.5
STALE = (re.compile(r'joint state stamp is ([0-9.]+) s old'),
         re.compile(r'joint states stale: last received ([0-9.]+) s ago'))


def assert_zeroed_for_stale_joint_states(data, fault):
    """
    Judge the outputs during a joint-state fault by stamps and the node's word, not a window.

    ``fault`` is the bag's (begin, end) [s of its schedule] of the joint states that are missing
    or invalid; the newest valid one is the last stamped before it. Each output carries its
    command's stamp, and a command is governed no earlier than it is stamped (the node runs on
    the bag's /clock). So every output of a command stamped more than joint_state_timeout after
    that joint state, until the fault ends, must be zero, and every non-zero output's command
    is stamped within the timeout of it. The node's diagnostics say so too: the first ERROR
    published after the joint state aged out names its age, over the timeout, counted from its
    stamp. After the fault the outputs move again.

    :returns: the age [s] the node reported
    """
    shift = (data['start_ns'] - bag_gen.T0_NS) * 1e-9
    begin, end = fault[0] - shift, fault[1] - shift
    newest = max(j[3] for j in data['joints'] if j[3] < begin)
    stamped = (data['cmd_out_stamp_ns'] - data['start_ns']) * 1e-9
    moving = np.any(data['cmd_out'] != 0.0, axis=1)
    during = (stamped > newest) & (stamped < end)
    aged = during & (stamped - newest > JOINT_STATE_TIMEOUT + CLOCK_EPS)
    assert np.any(aged) and not np.any(moving[aged]), stamped[aged & moving][:10]
    assert np.all(stamped[during & moving] - newest <= JOINT_STATE_TIMEOUT + CLOCK_EPS)
    errors = [(stamp, values['reason']) for _, stamp, level, values in
              diagnostics_stamped(data['path'])
              if level == 2 and stamp >= newest + JOINT_STATE_TIMEOUT - CLOCK_EPS]
    assert errors, 'no ERROR on /diagnostics after the joint state aged out'
    stamp, reason = errors[0]
    match = [m for m in (p.search(reason) for p in STALE) if m]
    assert match, reason
    age = float(match[0].group(1))
    # the age is printed to 1 ms (0.500 for 0.5003: over the timeout, rounded), judged when the
    # command was governed, before publication
    assert age + 0.0005 > JOINT_STATE_TIMEOUT and newest + age <= stamp + 0.0005 + CLOCK_EPS, \
        (reason, newest, stamp)
    assert np.any(moving[stamped > end])
    return age


def test_faults_dropout_zeroes_once_the_joint_state_is_stale(faults):
    data, report, _ = faults
    assert report['above_safe'] == 0
    (dropout,) = report['dropouts']
    assert dropout['gap_s'] >= 1.4
    age = assert_zeroed_for_stale_joint_states(data, bag_gen.DROPOUT)
    print(f'dropout: zeroed at {age:.3f} s of the newest joint state (node clock)')


def test_faults_missing_joint_and_recovery(faults):
    data, _, log = faults
    age = assert_zeroed_for_stale_joint_states(data, bag_gen.MISSING_JOINT)
    print(f'missing joint: zeroed at {age:.3f} s of the newest joint state (node clock)')
    assert 'lacks joints' in log and 'went backward' in log and 'non-finite positions' in log


def test_faults_non_finite_commands_give_zero(faults):
    data, _, log = faults
    before_burst = [p for p, t in zip(pairs(data), data['cmd_in_t'])
                    if bag_time(data, t) < bag_gen.BURST[0]]
    bad = [(c, o) for c, o, _ in before_burst if not np.all(np.isfinite(c))]
    assert len(bad) == 3 and all(not np.any(o) for _, o in bad)
    assert 'non-finite command' in log


def test_faults_burst_survived(faults):
    # 500 commands at 1 kHz: faster than braked_stop governs them (a few ms each). The governor
    # answers the newest waiting command and supersedes the others, so the burst's answers are
    # in order, its last command (or a newer one) is answered, and the commands after it are
    # answered as before.
    data, report, _ = faults
    t = np.array([bag_time(data, x) for x in data['cmd_out_t']])
    cmd_t = np.array([bag_time(data, x) for x in data['cmd_in_t']])
    in_burst = (cmd_t >= bag_gen.BURST[0]) & (cmd_t < bag_gen.BURST[1])
    answered = dict(command_pairs(data))
    burst = list(np.flatnonzero(in_burst))
    outputs = [answered[i] for i in burst if i in answered]
    assert outputs and outputs == sorted(outputs)
    # every command of the run without an answer is one the node counted
    _, superseded, dropped = assert_accounted(data, len(cmd_t))
    # the last of the burst is answered, or superseded by a newer command that is answered
    assert any(j in answered for j in range(burst[-1], len(cmd_t)))
    # and after it the governor answers as before: at least half the commands (at 25 Hz it
    # supersedes one only when the process waits for a CPU), not all zero
    after = t > bag_gen.BURST[1] + 0.5
    commands_after = int(np.sum(cmd_t > bag_gen.BURST[1] + 0.5))
    assert commands_after > 150
    assert np.sum(after) >= commands_after // 2 and np.any(data['cmd_out'][after])
    print(f'burst: {len(burst)} commands, {len(outputs)} answered ({superseded} superseded, '
          f'{dropped} dropped in the run); {report["commands"]} '
          f'commands recorded, {report["outputs"]} outputs')


def test_sqlite3_bag_replays(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rms_rate_governor.bags.rosbag import read_bag, TYPESTORE

    bag = tmp_path / 'session_head_sqlite3'
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3)
    writer.open()
    conns = {}
    for msg in read_bag(SESSION):
        if msg.timestamp - bag_gen.T0_NS > 4e9:
            break
        if msg.topic not in conns:
            conns[msg.topic] = writer.add_connection(msg.topic, msg.msgtype,
                                                     typestore=TYPESTORE)
        writer.write(conns[msg.topic], msg.timestamp, msg.data)
    writer.close()
    data, _ = run(str(bag), str(tmp_path / 'rec'), 1.0)
    report = analyse(data)
    assert report['above_safe'] == 0
    # every command answered or counted (a step that waited for a CPU longer than the 40 ms
    # between two commands supersedes one), plus the zero at the command timeout
    unanswered, _, _ = assert_accounted(data, 100)
    assert report['outputs'] - (100 - len(unanswered)) in (0, 1)
    assert np.max(np.abs(data['cmd_out'][:, 0])) > 0.04


def test_replay_errors_are_clear(tmp_path):
    out = subprocess.run([venv_executable('rms_bag_replay'), SESSION, '--record',
                          str(tmp_path / 'x')], capture_output=True, text=True, timeout=60,
                         check=False)
    assert out.returncode == 2 and '--record needs --topics' in out.stderr
    out = subprocess.run([venv_executable('rms_bag_replay'), SESSION, '--wait-timeout', '1'],
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 1 and 'without subscribers' in out.stderr
