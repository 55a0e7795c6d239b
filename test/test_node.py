"""The node in-process with real rclpy: overrides, set_parameters, governed commands."""

import gc
import math
from sys import _getframe as sys_getframe
import time

from builtin_interfaces.msg import Time
from helpers import CONFIG_1, srms_governor
import numpy as np
from probe import Probe
import pytest
import rclpy
from rclpy.parameter import Parameter

from rms_rate_governor.core.params import ParameterError
from rms_rate_governor.ros.node import RateGovernorNode, settle_heap


@pytest.fixture
def context():
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def make_node(context, **overrides):
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return RateGovernorNode(context=context, parameter_overrides=params)


def test_parameter_overrides_and_descriptors(context):
    node = make_node(context, mode='clip', stop_distance=0.3)
    try:
        assert node.config.mode == 'clip' and node.config.stop_distance == 0.3
        desc = node.describe_parameter('stop_distance')
        assert '[m]' in desc.description and desc.floating_point_range[0].step == 0.0
        assert node.describe_parameter('joint_names').read_only
    finally:
        node.destroy_node()


def test_publishes_its_urdf_as_robot_description(context):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    node = make_node(context, publish_robot_description=True)
    listener = rclpy.create_node('description_listener', context=context)
    got = []
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    # subscribed after the publication: transient local delivers it anyway
    listener.create_subscription(String, 'robot_description', lambda m: got.append(m.data),
                                 latched)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    try:
        end = time.monotonic() + 5.0
        while not got and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert got and '<robot name="srms">' in got[0]
    finally:
        executor.remove_node(listener)
        listener.destroy_node()
        node.destroy_node()


def test_invalid_override_refuses_to_start(context):
    with pytest.raises(ParameterError, match='all zero'):
        make_node(context, brake_torques=[0.0] * 6)


def test_set_parameters_accepted_and_rejected(context):
    node = make_node(context, tuning='open')
    try:
        before = node.config
        result = node.set_parameters([Parameter('brake_torques', value=[0.0] * 6)])[0]
        assert not result.successful and 'all zero' in result.reason
        assert node.config is before
        result = node.set_parameters([Parameter('stop_distance', value=-1.0)])[0]
        assert not result.successful and node.config is before
        result = node.set_parameters([Parameter('joint_names', value=['a', 'b'])])[0]
        assert not result.successful and 'read-only' in result.reason
        result = node.set_parameters([Parameter('mode', value='warp')])[0]
        assert not result.successful and 'not one of' in result.reason
        # Atomically: a valid and an invalid change together -> neither is applied.
        result = node.set_parameters_atomically([Parameter('stop_distance', value=0.3),
                                                 Parameter('payload_mass', value=-1.0)])
        assert not result.successful and node.config.stop_distance == before.stop_distance
        assert node.get_parameter('stop_distance').value == before.stop_distance
        result = node.set_parameters([Parameter('stop_distance', value=0.3)])[0]
        assert result.successful and node.config.stop_distance == 0.3
        assert node.governor.config is node.config
    finally:
        node.destroy_node()


def next_diagnostics(probe, command, tries=60):
    """
    Command every 50 ms until a /diagnostics message published after this call arrives.

    Returns the newest of those by publication stamp. Taken by their stamps, not by their
    arrival: a message published before the call (with the numbers of an earlier command) can
    arrive after it, and did under load.
    """
    since = probe.now()
    for _ in range(tries):
        probe.command(command)
        probe.spin_for(0.05)
        fresh = [d for d in probe.diagnostics if d[4] > since]
        if fresh:
            return max(fresh, key=lambda d: d[4])
    raise AssertionError(f'no /diagnostics published within {0.05 * tries:g} s of commands')


def test_diagnostics_name_the_parameter_set_that_bound_the_speed(context):
    # braked_stop with a declared brake tolerance: the speed is vouched for at the box's worst
    # corner, and /diagnostics names it, with the estimator and the vouching stop's length
    node = make_node(context, mode='proportional', brake_torque_tolerance=[0.1])
    probe = Probe(context)
    probe.executor.add_node(node)
    try:
        probe.q = list(CONFIG_1)
        assert probe.wait_for(lambda: node.monitor.q is not None, 5.0)
        out = probe.command_and_wait([0.5, 0, 0, 0, 0, 0])
        expected = srms_governor(mode='proportional', brake_torque_tolerance=[0.1]).step(
            CONFIG_1, [0.5, 0, 0, 0, 0, 0])
        np.testing.assert_allclose(out, expected.twist, rtol=1e-9, atol=1e-15)
        values = next_diagnostics(probe, [0.5, 0, 0, 0, 0, 0])[3]
        assert values['estimator'] == 'braked_stop'
        # one sign per joint: the end of its brake's tolerance that stops longest
        assert values['bound_by'] == expected.estimate.bound_by
        assert values['bound_by'].startswith('brakes ') and \
            set(values['bound_by'].split()[1]) <= {'+', '-'}
        # diagnostics carry six significant digits
        assert float(values['stop_time_s']) == pytest.approx(expected.estimate.stop.time,
                                                             rel=1e-5)
    finally:
        probe.executor.remove_node(node)
        probe.destroy()
        node.destroy_node()


def test_commands_are_governed_and_changes_take_effect_on_the_next(context):
    # the paper's estimator, whose safe speed goes with the square root of the stop distance
    node = make_node(context, mode='proportional', estimator='paper', tuning='open')
    probe = Probe(context)
    probe.executor.add_node(node)
    try:
        probe.q = list(CONFIG_1)
        assert probe.wait_for(lambda: node.monitor.q is not None, 5.0)
        out = probe.command_and_wait([0.5, 0, 0, 0, 0, 0])
        core = srms_governor(mode='proportional', estimator='paper')
        expected = core.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])
        np.testing.assert_allclose(out, expected.twist, rtol=1e-9, atol=1e-15)
        assert probe.wait_for(lambda: probe.limits, 3.0)
        _, limit = probe.limits[-1]
        np.testing.assert_allclose(limit, expected.max_safe, rtol=1e-9, atol=1e-15)
        # Four times the stop distance doubles the paper's safe speed.
        assert node.set_parameters([Parameter('stop_distance', value=4 * 0.6096)])[0].successful
        out2 = probe.command_and_wait([0.5, 0, 0, 0, 0, 0])
        assert out2[0] == pytest.approx(2.0 * out[0], rel=1e-9)
        # Diagnostics carry the numbers (the next periodic message, after the change).
        level, message, values = next_diagnostics(probe, [0.5, 0, 0, 0, 0, 0])[1:4]
        assert level == 0 and values['mode'] == 'proportional'
        assert float(values['v_max_m_s']) == pytest.approx(2.0 * expected.v_max, rel=1e-4)
        assert math.isnan(float(values['w_max_rad_s']))
    finally:
        probe.executor.remove_node(node)
        probe.destroy()
        node.destroy_node()


def test_a_burst_faster_than_the_governor_is_governed_newest_first(context, capfd):
    """
    Commands at 1 kHz into a governor that takes 4 ms: the newest waiting one is governed.

    The core is wrapped in a test double whose step sleeps 4 ms in 1 ms slices and publishes
    the burst's next command at each slice, so that commands arrive while the governor is busy,
    4 per step, whatever the machine's speed. The first of each 4 is taken by the executor and
    the node takes the other 3 behind it: when the process delivers at once (Fast DDS's
    intra-process delivery), 1 + 80 / 4 = 21 of the 81 commands are answered and 60
    superseded; how many depends on when each one is delivered, so the test does not count
    them. What it asserts: each output is for a command of the burst, in the order sent, the
    last one answered, some superseded, and the answers plus the superseded commands on
    /diagnostics (the first message published after the timeout's zero) are the commands sent.
    """
    burst = [Time(sec=1000 + k) for k in range(81)]
    slices = 4
    command = (0.5, 0, 0, 0, 0, 0)
    # the paper's estimator: the double alone makes the step slow
    node = make_node(context, mode='proportional', stamped=True, estimator='paper')
    probe = Probe(context, stamped=True)
    probe.executor.add_node(node)
    pending = list(burst)
    real_step = node.governor.step

    def slow_step(*args):
        for _ in range(slices):
            time.sleep(0.001)
            if pending:
                probe.command(command, stamp=pending.pop(0))
        return real_step(*args)

    try:
        probe.q = list(CONFIG_1)
        assert probe.wait_for(lambda: node.monitor.q is not None, 5.0)
        node.governor.step = slow_step
        core = srms_governor(mode='proportional', estimator='paper')
        expected = core.step(CONFIG_1, command).twist
        stamps = {(t.sec, t.nanosec): k for k, t in enumerate(burst)}
        before, limits_before = len(probe.outputs), len(probe.limit_msgs)
        t0 = time.monotonic()
        probe.command(command, stamp=pending.pop(0))

        def answered(k):
            return any(stamps.get((o[2].header.stamp.sec, o[2].header.stamp.nanosec)) == k
                       for o in probe.outputs[before:])

        assert probe.wait_for(lambda: answered(len(burst) - 1), 10.0)
        last = len(probe.outputs)
        # then the command timeout's zero (0.25 s), stamped with the node's time, and a
        # diagnostics message the node published after it (by its publication stamp: the
        # probe's executor may take an older message later)
        assert probe.wait_for(lambda: len(probe.outputs) > last, 2.0)
        zero = probe.outputs[last][2].header.stamp
        zeroed = zero.sec + zero.nanosec * 1e-9
        assert probe.wait_for(lambda: any(d[4] >= zeroed for d in probe.diagnostics), 2.0)
        probe.spin_for(0.1)
        outputs = probe.outputs[before:]
        index = [stamps.get((o[2].header.stamp.sec, o[2].header.stamp.nanosec))
                 for o in outputs]
        answers = index[:last - before]
        # every answer is to a command of the burst, in order, the last one included ...
        assert None not in answers and answers == sorted(set(answers)), answers
        assert answers[0] == 0 and answers[-1] == len(burst) - 1
        for out in outputs[:len(answers)]:
            np.testing.assert_allclose(out[1], expected, rtol=1e-9, atol=1e-15)
        limits = [stamps.get((m.header.stamp.sec, m.header.stamp.nanosec))
                  for m in probe.limit_msgs[limits_before:]]
        assert limits[:len(answers)] == answers
        # ... and after the last, only the timeout's zero, stamped with the node's time
        assert index[len(answers):] == [None] and outputs[-1][1] == (0.0,) * 6
        # /diagnostics: answers + superseded = commands received = commands sent
        values = [d[3] for d in sorted(probe.diagnostics, key=lambda d: d[4]) if d[0] > t0]
        final = next(d[3] for d in sorted(probe.diagnostics, key=lambda d: d[4])
                     if d[4] >= zeroed)
        assert int(final['commands']) == len(burst)
        assert int(final['commands_superseded']) == len(burst) - len(answers) > 0
        # and none dropped: the queue (depth 10) never held more than the 4 of a step
        assert final['commands_dropped'] == '0'
        # Governor.step's time: the double's 4 ms at least, in every message after a step
        assert float(final['step_ms_last']) >= 4.0
        maxima = [float(v['step_ms_max']) for v in values]
        assert any(math.isfinite(m) for m in maxima)
        assert all(m >= 4.0 for m in maxima if math.isfinite(m)), maxima
        # and the node said so in its log
        assert 'commands arrive faster than they are governed' in capfd.readouterr().err
        with capfd.disabled():
            print(f'burst of {len(burst)}: {len(answers)} answered, '
                  f'{final["commands_superseded"]} superseded, '
                  f'step_ms_last {final["step_ms_last"]}, step_ms_max {maxima}')
    finally:
        probe.executor.remove_node(node)
        probe.destroy()
        node.destroy_node()


def test_commands_a_full_queue_drops_are_counted(context):
    """
    A queue that overflows while the governor is busy: the dropped commands are counted.

    The core's test double holds its first step for 30 commands, published one per ms while it
    runs. ``~/cmd_in`` keeps the newest 10 (the default depth), so at least 20 never reach the
    node; it counts them from the gaps in the probe's sequence numbers. Asserted: answers,
    superseded and dropped add up to the commands sent, with at least 20 dropped, and the
    newest command answered.
    """
    burst = [Time(sec=2000 + k) for k in range(31)]
    command = (0.5, 0, 0, 0, 0, 0)
    node = make_node(context, mode='proportional', stamped=True, estimator='paper')
    probe = Probe(context, stamped=True)
    probe.executor.add_node(node)
    pending = list(burst[1:])
    real_step = node.governor.step

    def held_step(*args):
        while pending:
            time.sleep(0.001)
            probe.command(command, stamp=pending.pop(0))
        time.sleep(0.05)
        return real_step(*args)

    try:
        probe.q = list(CONFIG_1)
        assert probe.wait_for(lambda: node.monitor.q is not None, 5.0)
        assert probe.wait_for(lambda: node.cmd_sub.get_publisher_count() == 1, 5.0)
        node.governor.step = held_step
        stamps = {(t.sec, t.nanosec): k for k, t in enumerate(burst)}
        before = len(probe.outputs)
        probe.command(command, stamp=burst[0])

        def answers():
            return [stamps.get((o[2].header.stamp.sec, o[2].header.stamp.nanosec))
                    for o in probe.outputs[before:]]

        assert probe.wait_for(lambda: len(burst) - 1 in answers(), 10.0)
        # a diagnostics message published after the last answer was seen here: by then the
        # node had counted the whole burst (one published before it can be taken after it)
        done = probe.now()
        assert probe.wait_for(lambda: any(d[4] > done for d in probe.diagnostics), 3.0)
        got = [k for k in answers() if k is not None]
        assert got == sorted(set(got)) and got[0] == 0
        final = next(d[3] for d in probe.diagnostics if d[4] > done)
        received, dropped = int(final['commands']), int(final['commands_dropped'])
        assert received + dropped == len(burst), final
        assert int(final['commands_superseded']) + dropped == len(burst) - len(got), final
        assert dropped >= len(burst) - 1 - 10, final
    finally:
        probe.executor.remove_node(node)
        probe.destroy()
        node.destroy_node()


def test_a_command_waiting_when_the_timeout_fires_is_governed_not_zeroed(context):
    """
    A step longer than ``command_timeout`` with the next command already waiting: no zero.

    The double holds the first step for 0.4 s (the timeout is 0.25 s) and publishes the next
    command meanwhile, so when the step ends the watchdog is due and a command is waiting. The
    outputs must be the two answers, in order, with no timeout zero between them; the timeout's
    zero comes only after the last.
    """
    first, second = Time(sec=3000), Time(sec=3001)
    command = (0.5, 0, 0, 0, 0, 0)
    node = make_node(context, mode='proportional', stamped=True, estimator='paper')
    probe = Probe(context, stamped=True)
    probe.executor.add_node(node)
    real_step = node.governor.step
    calls = []

    def held_step(*args):
        calls.append(1)
        if len(calls) == 1:
            probe.command(command, stamp=second)
            time.sleep(0.4)
        return real_step(*args)

    try:
        probe.q = list(CONFIG_1)
        assert probe.wait_for(lambda: node.monitor.q is not None, 5.0)
        node.governor.step = held_step
        before = len(probe.outputs)
        probe.command(command, stamp=first)
        assert probe.wait_for(lambda: len(probe.outputs) >= before + 3, 5.0)
        probe.spin_for(0.1)
        stamps = [(o[2].header.stamp.sec, o[1] == (0.0,) * 6) for o in probe.outputs[before:]]
        assert stamps[:2] == [(3000, False), (3001, False)], stamps
        assert len(stamps) == 3 and stamps[2][1], stamps
    finally:
        probe.executor.remove_node(node)
        probe.destroy()
        node.destroy_node()


def test_the_settled_heap_is_out_of_the_collectors_way(context):
    # What exists once the node is warm is frozen, so a full collection walks only what came
    # after (the node's main() settles the heap before it spins). What matters: nearly all of
    # the warm heap is frozen, and a session of governed commands leaves the collector little
    # to walk and frees next to nothing of the frozen heap. Reference counting can still free
    # frozen objects (a full collection once lowered 535,499 frozen to 535,497), so the frozen
    # count is not compared exactly.
    node = make_node(context, mode='proportional')
    probe = None
    try:
        settle_heap()
        frozen, unfrozen = gc.get_freeze_count(), len(gc.get_objects())
        assert frozen > 50000 and unfrozen <= 0.001 * frozen, (frozen, unfrozen)
        probe = Probe(context)
        probe.executor.add_node(node)
        warm = gc.get_freeze_count()
        probe.q = list(CONFIG_1)
        assert probe.wait_governing()
        answers = [probe.command_and_wait([0.5 * (k % 5) / 4, 0, 0, 0, 0, 0.01])
                   for k in range(60)]
        assert all(a is not None for a in answers) and node.commands >= 60
        left = len(gc.get_objects())
        start = time.perf_counter()
        collected = gc.collect()
        seconds = time.perf_counter() - start
        after = gc.get_freeze_count()
        # a session's leftovers are small next to the frozen heap: under 2 %
        assert left <= 0.02 * warm, (left, warm)
        # and the frozen heap is kept: at least 99.9 % of it after the session's collection
        assert after >= 0.999 * warm, (after, warm)
    finally:
        if probe is not None:
            probe.executor.remove_node(node)
            probe.destroy()
        gc.unfreeze()
        node.destroy_node()
    print(f'frozen {warm} objects ({frozen} by the node); after 60 commands {left} unfrozen, '
          f'{collected} collected, {warm - after} frozen freed; the full collection took '
          f'{seconds * 1e3:.1f} ms')


def test_the_motion_monitor_reports_a_motion_that_overshoots(context):
    # joint states with velocities: the node predicts the braked stop of the motion the arm is
    # making, publishes its use of each limit on ~/stop_margin and goes to ERROR on
    # /diagnostics while that motion could not be stopped within them (here: a rate
    # controller that overshoots the governed command by 60 %)
    from std_msgs.msg import Float64MultiArray
    from rms_rate_governor.core.governor import build_governor, ERROR, STOP_MARGIN_FIELDS
    from rms_rate_governor.core.params import build_config

    node = make_node(context, mode='proportional')
    probe = Probe(context)
    margins = []
    probe.node.create_subscription(Float64MultiArray, '/rate_governor/stop_margin',
                                   margins.append, 10)
    probe.executor.add_node(node)
    core = build_governor(build_config({'mode': 'proportional'}))
    governed = core.step(CONFIG_1, [1.0, 0, 0, 0, 0, 0])
    qdot = np.linalg.lstsq(core.arm.state(CONFIG_1).jacobian, governed.twist, rcond=None)[0]
    try:
        probe.q = list(CONFIG_1)
        assert probe.wait_for(lambda: node.monitor.q is not None, 5.0)
        # one command, then its timeout: the governed output's own level is OK
        probe.command_and_wait([1e-3, 0, 0, 0, 0, 0])
        for factor, over in ((0.5, False), (1.6, True)):
            probe.velocities = list(factor * qdot)
            expected = core.stop_margin(CONFIG_1, factor * qdot)
            seen = len(margins)
            assert probe.wait_for(lambda: len(margins) > seen + 1, 5.0)
            msg = margins[-1]
            assert msg.layout.dim[0].label == ','.join(STOP_MARGIN_FIELDS)
            assert msg.layout.dim[0].size == len(msg.data) == len(STOP_MARGIN_FIELDS)
            np.testing.assert_allclose(msg.data, expected.values(), rtol=1e-9)
            travel = msg.data[STOP_MARGIN_FIELDS.index('travel_use')]
            # the stop's travel goes with the square of the speed; at the governed speed it
            # uses about 0.99 of stop_distance
            assert travel == pytest.approx(factor ** 2 * 0.99, rel=0.03)
            assert (expected.level == ERROR) == over
            level = lambda: probe.diagnostics and probe.diagnostics[-1][1]  # noqa: E731
            assert probe.wait_for(lambda: (level() == ERROR) == over and
                                  'motion_travel_use' in probe.diagnostics[-1][3], 5.0)
            values = probe.diagnostics[-1][3]
            assert float(values['motion_travel_use']) == pytest.approx(travel, rel=1e-5)
            if over:
                assert 'motion monitor' in probe.diagnostics[-1][2]
                assert 'stop_distance' in values['motion']
        # no velocities: nothing to monitor, the ERROR goes
        probe.velocities = None
        assert probe.wait_for(lambda: probe.diagnostics[-1][1] != ERROR and
                              probe.diagnostics[-1][3]['motion'] == 'no joint velocities', 5.0)
    finally:
        probe.executor.remove_node(node)
        probe.destroy()
        node.destroy_node()


def test_keepout_zones_change_at_run_time_and_are_validated(context):
    from rclpy.parameter import Parameter as P

    node = make_node(context, tuning='open')
    try:
        plane = P('keepout_half_spaces', P.Type.DOUBLE_ARRAY, [0.0, 0.0, 7.874, 0.0, 0.0, 1.0])
        assert node.set_parameters([plane])[0].successful
        assert node.config.keepout_half_spaces.tolist() == [0.0, 0.0, 7.874, 0.0, 0.0, 1.0]
        assert node.governor.config.zone_names == ('half_space0',)
        bad = node.set_parameters([P('keepout_boxes', P.Type.DOUBLE_ARRAY, [1.0] * 5)])[0]
        assert not bad.successful and '6 per zone' in bad.reason
        assert node.config.keepout_boxes.size == 0
        cleared = P('keepout_half_spaces', P.Type.DOUBLE_ARRAY, [])
        assert node.set_parameters([cleared])[0].successful
        assert node.config.zone_names == ()
    finally:
        node.destroy_node()


def test_markers_show_the_zones_the_payload_box_and_the_twists(context):
    # ~/markers decoded: the bundled bay's zones and the payload box in the URDF's base frame,
    # at the arm's configuration, the governed and the maximum safe twist at the tool
    from visualization_msgs.msg import Marker, MarkerArray
    from helpers import CONFIG_32K
    from rms_rate_governor.core.braked_stop import FloatingChain
    from rms_rate_governor.core.governor import urdf_text
    from rms_rate_governor.core.params import load_yaml_parameters

    values = load_yaml_parameters(CONFIG_32K)
    values['mode'] = 'proportional'
    node = make_node(context, **values)
    probe = Probe(context)
    arrays = []
    probe.node.create_subscription(MarkerArray, '/rate_governor/markers', arrays.append, 10)
    probe.executor.add_node(node)
    try:
        probe.q = list(CONFIG_1)
        assert probe.wait_for(lambda: node.monitor.q is not None, 5.0)
        out = probe.command_and_wait([0.5, 0, 0, 0, 0, 0])
        seen = len(arrays)
        for _ in range(40):     # commanding (within command_timeout) until markers come
            probe.command([0.5, 0, 0, 0, 0, 0])
            probe.spin_for(0.05)
            if len(arrays) > seen:
                break
        markers = arrays[-1].markers
        assert markers[0].action == Marker.DELETEALL
        shapes = {(m.ns, m.text): m for m in markers[1:]}
        assert all(m.header.frame_id == 'orbiter' for m in markers[1:])
        cfg = node.config
        for k, name in enumerate(cfg.zone_names):
            box = cfg.keepout_boxes[6 * k:6 * k + 6]
            m = shapes[('keepout', name)]
            assert m.type == Marker.CUBE
            np.testing.assert_allclose([m.pose.position.x, m.pose.position.y,
                                        m.pose.position.z], 0.5 * (box[:3] + box[3:]),
                                       atol=1e-12)
            np.testing.assert_allclose([m.scale.x, m.scale.y, m.scale.z], box[3:] - box[:3],
                                       atol=1e-12)
        # the payload box: its corners where the kinematics put them
        m = shapes[('payload', 'payload')]
        p, r = FloatingChain(urdf_text(cfg), node.governor.arm).tool_pose(CONFIG_1)
        np.testing.assert_allclose([m.pose.position.x, m.pose.position.y, m.pose.position.z],
                                   p + r @ cfg.payload_box[:3], atol=1e-9)
        quat = np.array([m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                         m.pose.orientation.w])
        x, y, z, w = quat
        rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(rot, r, atol=1e-9)
        np.testing.assert_allclose([m.scale.x, m.scale.y, m.scale.z], 2 * cfg.payload_box[3:])
        # the arrows start at the tool and point along the twists (base frame)
        state = node.governor.arm.state(CONFIG_1)
        for ns, twist in (('commanded', out), ('max_safe', probe.limits[-1][1])):
            arrow = shapes[(ns, 'linear')]
            assert arrow.type == Marker.ARROW
            start, end = [np.array([pt.x, pt.y, pt.z]) for pt in arrow.points]
            np.testing.assert_allclose(start, p, atol=1e-9)
            np.testing.assert_allclose(end - start, 10.0 * state.rot_base_command @
                                       np.array(twist[:3]), atol=1e-9)
        envelope = shapes[('stop_envelope', 'tool')]
        assert envelope.type == Marker.SPHERE and envelope.scale.x > 0.0
    finally:
        probe.executor.remove_node(node)
        probe.destroy()
        node.destroy_node()


@pytest.fixture
def own_signals():
    """Let ``signals`` take SIGINT and SIGTERM in this process, and give them back after."""
    import signal

    from rms_rate_governor.ros import signals

    before = {s: signal.getsignal(s) for s in signals.SIGNALS}
    signals.install()
    try:
        yield signals
    finally:
        signals.stopping()
        for signum, handler in before.items():
            signal.signal(signum, handler)


@pytest.mark.filterwarnings('ignore::pytest.PytestUnraisableExceptionWarning')
def test_a_signal_before_the_spin_interrupts_the_start_up(own_signals):
    import os
    import signal
    import weakref

    with pytest.raises(own_signals.Interrupted, match='SIGTERM'):
        os.kill(os.getpid(), signal.SIGTERM)
        # the handler runs between two bytecodes of this thread: at the latest in this loop
        for _ in range(10 ** 6):
            pass
    assert own_signals.received() == ['SIGTERM']
    assert signal.getitimer(signal.ITIMER_REAL)[0] > 0.0  # to raise it again
    signal.setitimer(signal.ITIMER_REAL, 0.0)

    # raised where Python ignores exceptions (a weakref callback, as importlib's module locks
    # have), the Interrupted is lost: it comes again RERAISE later, until the start-up ends
    class Thing:
        pass

    def callback(_ref):
        own_signals._handler(signal.SIGINT, sys_getframe())

    with pytest.raises(own_signals.Interrupted, match='SIGTERM'):
        thing = Thing()
        ref = weakref.ref(thing, callback)
        del thing  # the callback raises, and Python prints "Exception ignored in ..."
        assert ref() is None
        time.sleep(2.0)  # the SIGALRM of RERAISE interrupts it
    own_signals.stopping()
    assert signal.getitimer(signal.ITIMER_REAL)[0] == 0.0


# A namedtuple returned by a compiled function: numba's wrapper boxes it by unpickling its class
# in Python (numba.core.serialize._numba_unpickle) and calls the result without checking it. The
# profile hook sends SIGINT as that Python code starts, so the handler runs inside it.
SIGNAL_IN_THE_WRAPPER = """
import collections, os, signal, sys, time
import numba
if sys.argv[1] == 'ours':
    from rms_rate_governor.ros import signals
    signals.install()
else:
    # Python's own handler, as a process started from a terminal has it (one started in the
    # background by a non-interactive shell inherits SIGINT ignored, and Python keeps that)
    signal.signal(signal.SIGINT, signal.default_int_handler)
Pair = collections.namedtuple('Pair', 'a b')

@numba.njit
def make(x):
    return Pair(x, x + 1.0)

make(1.0)

def profile(frame, event, arg):
    if event == 'call' and frame.f_code.co_name == '_numba_unpickle':
        sys.setprofile(None)
        os.kill(os.getpid(), signal.SIGINT)

sys.setprofile(profile)
try:
    print('returned', make(2.0), flush=True)
    time.sleep(0.5)
except BaseException as err:
    print('raised', type(err).__name__, flush=True)
    if sys.argv[1] == 'ours':
        signals.stopping()
"""


def test_a_signal_inside_a_kernels_wrapper_waits_until_it_returns(tmp_path):
    # Python's own SIGINT handler raises KeyboardInterrupt inside the wrapper's Python code, and
    # the wrapper then calls a NULL pointer: the process dies (SIGSEGV, as in a core dump of a
    # governor signalled under load). The start-up's handler looks again 10 ms later (SIGALRM),
    # once the call has returned, and then ends the start-up.
    import subprocess
    import sys

    script = tmp_path / 'signal_in_the_wrapper.py'
    script.write_text(SIGNAL_IN_THE_WRAPPER)
    runs = {mode: subprocess.run([sys.executable, str(script), mode], capture_output=True,
                                 text=True, timeout=120) for mode in ('default', 'ours')}
    default, ours = runs['default'], runs['ours']
    assert default.returncode != 0 and 'returned' not in default.stdout, default
    assert ours.returncode == 0, ours
    assert ours.stdout.splitlines() == ['returned Pair(a=2.0, b=3.0)', 'raised Interrupted'], \
        ours
    print(f'default handler: exit {default.returncode}; ours: exit 0, {ours.stdout!r}')


def test_a_start_up_that_does_not_end_after_a_signal_ends_at_its_deadline(tmp_path):
    # whatever keeps the start-up going (a long call, an Interrupted lost), a thread that saw
    # the signal through the wakeup fd ends the process with exit 0 at the deadline
    import subprocess
    import sys

    script = tmp_path / 'deadline.py'
    script.write_text(
        'import os, signal, time\n'
        'from rms_rate_governor.ros import signals\n'
        "signals.install(deadline=0.3, name='probe')\n"
        'sent = False\n'
        'while True:\n'
        '    try:\n'
        '        if not sent:\n'
        '            sent = True\n'
        '            os.kill(os.getpid(), signal.SIGINT)\n'
        '        time.sleep(0.01)\n'
        '    except signals.Interrupted:\n'
        '        pass  # a start-up that loses it, every time\n')
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run
    assert run.stderr == 'probe: SIGINT during start-up, which had not ended 0.3 s after it: ' \
        'exit now\n', run


def test_code_a_wrapper_calls_is_recognised(own_signals):
    # the frames the handler must not raise in: numba's unpickling of a class (and what it
    # calls) and code built by eval (a namedtuple's __new__); any other frame it may
    import os
    import signal

    import numba

    serialize = os.path.join(os.path.dirname(numba.__file__), 'core', 'serialize.py')
    scope = {}
    exec(compile('def _numba_unpickle(f):\n    return f()\n', serialize, 'exec'), scope)
    inside = scope['_numba_unpickle'](sys_getframe)
    built = eval('(lambda f: f())', {})(sys_getframe)
    assert own_signals._unchecked(inside) and own_signals._unchecked(built)
    assert not own_signals._unchecked(sys_getframe())
    own_signals._received.append(signal.SIGINT)
    try:
        own_signals._handler(signal.SIGINT, inside)  # deferred: no exception
        assert signal.getitimer(signal.ITIMER_REAL)[0] > 0.0
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
    with pytest.raises(own_signals.Interrupted, match='SIGINT'):
        own_signals._handler(signal.SIGALRM, sys_getframe())


def test_an_error_raised_while_a_signal_is_taken_ends_the_start_up(own_signals):
    # C code that gets the Interrupted from Python code may raise its own error: numpy's C
    # extension, interrupted while it imported datetime, raised ImportError (exit 1, in the
    # loop of bench/sigint_loop.py); with a signal taken in the start-up that is the signal's
    import signal

    failure = ImportError('Importing the numpy C-extensions failed.')
    assert not own_signals.caused(failure)
    assert own_signals.caused(own_signals.Interrupted('SIGINT'))
    own_signals._received.append(signal.SIGINT)
    assert own_signals.caused(failure)
    own_signals.stopping()
    assert not own_signals.caused(failure)


@pytest.mark.parametrize('signame', ['SIGINT', 'SIGTERM'])
def test_a_signal_while_spinning_ends_the_spin_and_nothing_else(context, own_signals, signame):
    # rclpy's own handlers would shut the context down from their thread at this moment; these
    # processes take the signal instead: the spin ends between two waits, the context is still
    # valid (this thread tears it down), and a second signal, while stopping, raises nothing
    import os
    import signal

    node = rclpy.create_node('signal_test', context=context)
    fired = []

    def tick():
        fired.append(time.monotonic())
        if len(fired) == 3:
            os.kill(os.getpid(), getattr(signal, signame))

    node.create_timer(0.01, tick)
    try:
        start = time.monotonic()
        own_signals.spin(node, poll=0.05)
        assert own_signals.received() == [signame]
        assert len(fired) >= 3 and context.ok()
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(10 ** 5):
            pass
        assert own_signals.received() == [signame, 'SIGINT']
    finally:
        node.destroy_node()
    print(f'{signame}: the spin ended {time.monotonic() - fired[2]:.3f} s after the signal '
          f'({time.monotonic() - start:.3f} s in all)')


def test_main_inits_rclpy_without_its_signal_handlers(monkeypatch, own_signals):
    # the governor's main() spins with signals.spin on a context whose shutdown is its own
    from rclpy.signals import SignalHandlerOptions

    from rms_rate_governor.ros import node as node_module

    seen = {}

    def spin(node, **_):
        seen['context_ok'] = node.context.ok()
        seen['handlers'] = rclpy.signals.get_current_signal_handlers_options()

    monkeypatch.setattr(node_module.signals, 'spin', spin)
    monkeypatch.setattr(node_module, 'settle_heap', lambda: None)
    assert node_module.main([]) == 0
    assert seen == {'context_ok': True, 'handlers': SignalHandlerOptions.NO}
    assert not rclpy.ok()
