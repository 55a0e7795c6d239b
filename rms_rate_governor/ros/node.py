"""
RateGovernorNode: the ROS 2 shell around :class:`~rms_rate_governor.core.governor.Governor`.

It converts messages, keeps the parameter snapshot and publishes the governed command, the
maximum safe twist and /diagnostics. All arithmetic is in the core.

Commands that arrive faster than the core governs them are not queued up: each time the node
governs, it takes every command already waiting and governs the newest, with the newest joint
state (the joint states waiting too are taken first). The older commands get no output; they are
counted on /diagnostics (``commands_superseded``). So are the commands that never reached the node
(``commands_dropped``): the oldest of a full ``~/cmd_in`` queue (keep-last) while the node was
busy, or lost on the way, seen as gaps in the publisher's sequence numbers.

Its safety configuration (docs/security.md): the safety checksum is logged at start and on every
change and published on /diagnostics; with ``tuning: locked`` every safety parameter is refused
at run time; an ``expected_safety_checksum`` that differs stops the start-up; each accepted change
is logged at WARN and published on the latched ``~/safety_config``; with ``single_source`` a
command gets zero while ``~/cmd_in`` has more than one publisher.

Layer: ros (the node shell; uses the core).
"""

import gc
import math
import os
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Twist, TwistStamped
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile, \
    ReliabilityPolicy
from rclpy.qos_overriding_options import InvalidQosOverridesError, QoSOverridingOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray, MultiArrayDimension, String
from visualization_msgs.msg import Marker, MarkerArray

from . import signals
from ..core.governor import build_governor, ERROR, Governed, JointStateMonitor, LEVEL_NAMES, OK, \
    STOP_MARGIN_FIELDS, StopMargin, urdf_text, zero
from ..core.model import ModelError
from ..core.params import build_config, ParameterError, PARAMETERS, SPECS
from ..core.safety import COVERED, safety_checksum, safety_yaml, value_text
from ..core.scene import scene

_TYPES = {
    'double': ParameterType.PARAMETER_DOUBLE,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'string': ParameterType.PARAMETER_STRING,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY,
    'bool': ParameterType.PARAMETER_BOOL,
}
# How often the command watchdog looks for a command timeout [s].
WATCHDOG_PERIOD = 0.02
QOS_OVERRIDES = 'qos_overrides.'
LOG_THROTTLE = 1.0
DIAGNOSTIC_NAME = 'rate_governor: payload rate limit'
# How often the motion monitor predicts the braked stop of the arm's present motion, from the
# newest joint state with velocities [s]: one stop and its error-bound run, a median of 2.6 ms
# (at most 3.2 ms) of CPU with the SRMS and the bay's zones (2026-12-16), so about 3 % of one
# core; a command that arrives meanwhile waits for it.
MONITOR_PERIOD = 0.1
# How often ~/markers is published [s]
MARKER_PERIOD = 0.5
_MARKER_TYPES = {'box': Marker.CUBE, 'arrow': Marker.ARROW, 'sphere': Marker.SPHERE}
# ~/stop_margin's one dimension: its label lists the fields of data, in order
STOP_MARGIN_LABEL = ','.join(STOP_MARGIN_FIELDS)
RCLError = rclpy_implementation.RCLError
# the output's reason while ~/cmd_in has more than one publisher and single_source is set
MANY_SOURCES = 'more than one command source: use twist_mux upstream'
_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def descriptor(spec) -> ParameterDescriptor:
    """Return the ROS parameter descriptor of one contract entry."""
    unit = f' [{spec.unit}]' if spec.unit else ''
    frame = f' Frame: {spec.frame}.' if spec.frame else ''
    desc = ParameterDescriptor(name=spec.name, type=_TYPES[spec.kind],
                               description=spec.description + unit + frame,
                               read_only=spec.read_only)
    if spec.kind == 'double' and spec.lower is not None and spec.upper is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.lower),
                                                        to_value=float(spec.upper), step=0.0)]
    if spec.choices:
        desc.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    elif spec.kind == 'double_array' and spec.range_text():
        desc.additional_constraints = 'every element in ' + spec.range_text()
    return desc


def _fill(twist, values: np.ndarray) -> None:
    """Set a Twist from ``[vx, vy, vz, wx, wy, wz]``."""
    vx, vy, vz, wx, wy, wz = values.tolist()
    twist.linear.x, twist.linear.y, twist.linear.z = vx, vy, vz
    twist.angular.x, twist.angular.y, twist.angular.z = wx, wy, wz


def _check_command_qos(qos: QoSProfile) -> SetParametersResult:
    """Accept a command topic's QoS after its overrides when it keeps at least one message."""
    if qos.history == HistoryPolicy.KEEP_LAST and qos.depth < 1:
        return SetParametersResult(successful=False,
                                   reason=f'depth must be at least 1, got {qos.depth}')
    return SetParametersResult(successful=True)


def _float(x: float) -> str:
    return 'nan' if not math.isfinite(x) else f'{x:.6g}'


class RateGovernorNode(Node):
    """Govern hand-controller twists so that the brakes can always stop the payload."""

    def __init__(self, **kwargs):
        super().__init__('rate_governor', **kwargs)
        for spec in PARAMETERS:
            # an empty list has no type of its own: such a parameter is declared by its type
            # and is unset until given (an unset one reads as its empty default)
            default = spec.default if spec.default != [] else Parameter.Type(_TYPES[spec.kind])
            self.declare_parameter(spec.name, default, descriptor(spec))
        self.config = build_config(self._current_values())
        self.urdf = urdf_text(self.config)
        self.checksum = safety_checksum(self.config, self.urdf)
        expected = self.config.expected_safety_checksum
        if expected and expected != self.checksum:
            raise ParameterError(f'the safety checksum is {self.checksum}, not the '
                                 f'expected_safety_checksum {expected}: this is not the audited '
                                 'configuration (rms_rate_limit --config FILE --json prints a '
                                 "params file's checksum)")
        self.governor = build_governor(self.config)
        self.governor.warm()
        self._last_log = {}
        self.monitor = JointStateMonitor(self.config.joint_names,
                                         self.config.joint_state_timeout)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.msg_type = TwistStamped if self.config.stamped else Twist
        command_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # history, depth and reliability of the command topics can be set at start-up the
        # standard way, e.g. -p qos_overrides./rate_governor/cmd_in.subscription.depth:=100
        overridable = QoSOverridingOptions.with_default_policies(callback=_check_command_qos)
        try:
            self.cmd_pub = self.create_publisher(self.msg_type, '~/cmd_out', command_qos,
                                                 qos_overriding_options=overridable)
            self.limit_pub = self.create_publisher(TwistStamped, '~/max_safe_twist',
                                                   command_qos,
                                                   qos_overriding_options=overridable)
            self.cmd_sub = self.create_subscription(
                self.msg_type, '~/cmd_in', self._on_command, command_qos,
                qos_overriding_options=overridable)
        except (InvalidQosOverridesError, ValueError, KeyError, TypeError) as err:
            raise ParameterError(f'invalid qos_overrides of a command topic: {err}') from err
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.margin_pub = self.create_publisher(Float64MultiArray, '~/stop_margin', 10)
        self.marker_pub = self.create_publisher(MarkerArray, '~/markers', 1)
        self.motion: StopMargin = None
        self.motion_stamp = None
        self.description_pub = None
        if self.config.publish_robot_description:
            self.description_pub = self.create_publisher(String, 'robot_description', _LATCHED)
            self.description_pub.publish(String(data=self.urdf))
        self.safety_pub = self.create_publisher(String, '~/safety_config', _LATCHED)
        self._publish_safety_config()
        # publishers on ~/cmd_in when the last command came (single_source zeroes more than 1)
        self.sources = 0
        self.joint_sub = self.create_subscription(JointState, 'joint_states',
                                                  self._on_joint_state,
                                                  qos_profile_sensor_data)
        self.last: Governed = zero(ERROR, 'no command received yet')
        self.last_command_time = None
        self.timed_out = True
        self.commands = 0
        self.superseded = 0
        self.dropped = 0
        # the last command's publication sequence number (None: none yet, or not one publisher)
        self.last_sequence = None
        # Governor.step of the last governed command and the longest since the last
        # /diagnostics message [ms]; -inf (published as nan) when there is none
        self.step_ms_last = -math.inf
        self.step_ms_max = -math.inf
        self.last_published_level = None
        self.watchdog = self.create_timer(WATCHDOG_PERIOD, self._watchdog)
        self.motion_timer = self.create_timer(MONITOR_PERIOD, self._monitor_motion)
        self.marker_timer = self.create_timer(MARKER_PERIOD, self._publish_markers)
        self.diag_timer = self.create_timer(self.config.diagnostic_period,
                                            self._publish_diagnostics)
        self.get_logger().info(
            f'governing {list(self.config.joint_names)} of {self.config.base_frame} -> '
            f'{self.config.tool_frame} in {self.config.command_frame}, mode '
            f'{self.config.mode}, {"TwistStamped" if self.config.stamped else "Twist"}')
        matches = ' (the expected one)' if expected else ''
        if self.config.tuning == 'locked':
            tuning = 'tuning locked: no safety parameter can be changed at run time'
        else:
            tuning = ('tuning open: safety parameters can be changed at run time, each change '
                      'logged at WARN and published on ~/safety_config')
        self.get_logger().info(f'safety checksum {self.checksum}{matches}; {tuning}; '
                               f'single_source {str(self.config.single_source).lower()}')

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _current_values(self):
        values = {}
        for spec in PARAMETERS:
            try:
                value = self.get_parameter(spec.name).value
            except ParameterUninitializedException:
                value = None
            values[spec.name] = spec.default if value is None else value
        return values

    def _validate_parameters(self, parameters) -> SetParametersResult:
        values = self._current_values()
        for param in parameters:
            if param.name.startswith(QOS_OVERRIDES):
                # read-only, declared by rclpy when the topics are created
                continue
            if param.name not in SPECS:
                return SetParametersResult(successful=False,
                                           reason=f'unknown parameter {param.name!r}')
            if param.name in COVERED and self.config.tuning == 'locked':
                reason = (f'{param.name} is a safety parameter and tuning is locked (read-only '
                          'parameter tuning: locked): start the node with tuning:=open to '
                          'change safety parameters at run time')
                self.get_logger().warning(f'rejected parameter change: {reason}')
                return SetParametersResult(successful=False, reason=reason)
            values[param.name] = SPECS[param.name].default if param.value is None else \
                param.value
        try:
            build_config(values)
        except ParameterError as err:
            self.get_logger().warning(f'rejected parameter change: {err}')
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        parameters = [p for p in parameters if not p.name.startswith(QOS_OVERRIDES)]
        if not parameters:
            return
        old = self.config
        self.config = build_config(self._current_values())
        self.governor.config = self.config
        self.monitor.timeout = self.config.joint_state_timeout
        if self.config.diagnostic_period != old.diagnostic_period:
            self.destroy_timer(self.diag_timer)
            self.diag_timer = self.create_timer(self.config.diagnostic_period,
                                                self._publish_diagnostics)
        before, self.checksum = self.checksum, safety_checksum(self.config, self.urdf)
        names = [p.name for p in parameters]
        expected = self.config.expected_safety_checksum
        audited = '' if not expected or expected == self.checksum else \
            f', not the expected_safety_checksum {expected}'
        for name in names:
            if name not in COVERED:
                continue
            was, now = value_text(getattr(old, name)), value_text(getattr(self.config, name))
            if was == now:
                continue
            self.get_logger().warning(f'safety parameter {name} changed from {was} to {now}: '
                                      f'safety checksum {before} -> {self.checksum}{audited}')
        others = [name for name in names if name not in COVERED]
        if others:
            self.get_logger().info(f'parameters changed: {", ".join(others)}')
        if self.checksum != before:
            self._publish_safety_config()

    def _publish_safety_config(self) -> None:
        """Publish the safety parameters and their checksum on ``~/safety_config`` (latched)."""
        self.safety_pub.publish(String(data=safety_yaml(self.config, self.urdf,
                                                        self.get_fully_qualified_name())))

    def _log_throttled(self, level: str, text: str, key: str = '') -> None:
        """
        Log at most once per second per level, or per ``key`` when one is given.

        rclpy's own ``throttle_duration_sec`` inspects the caller's stack frame on every call,
        even a suppressed one: about 150 us, more than governing the command.

        :param level: ``'error'`` or ``'warning'``
        :param text: the message
        :param key: what is throttled together (default: the level)
        """
        now = time.monotonic()
        key = key or level
        if now - self._last_log.get(key, -math.inf) >= LOG_THROTTLE:
            self._last_log[key] = now
            # one call site per severity: rclpy refuses a severity change at a call site
            if level == 'error':
                self.get_logger().error(text)
            else:
                self.get_logger().warning(text)

    def _on_joint_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        why = self.monitor.update(msg.name, msg.position, stamp if stamp > 0.0 else None,
                                  self._now(), msg.velocity if len(msg.velocity) else None)
        if why:
            self._log_throttled('warning', f'dropped joint state: {why}')

    def _on_command(self, msg, info) -> None:
        """
        Govern the newest command: ``msg``, or the last of those already waiting behind it.

        The executor takes one message per subscription each time it waits, so commands that
        arrived while the previous one was governed would be answered one by one, ever later.
        Instead they are all taken here, without waiting, and only the newest is governed; the
        others are superseded: counted, and answered by nothing. When commands come slower than
        the governor, nothing is waiting and ``msg`` is governed at once.

        :param msg: the command the executor took (Twist, or TwistStamped with ``stamped``)
        :param info: its message info (rclpy's dict: ``publication_sequence_number``...)
        """
        superseded = 0
        self.sources = self.cmd_sub.get_publisher_count()
        self._count_dropped(info)
        while True:
            taken = self._take_command()
            if taken is None:
                break
            msg = taken[0]
            self._count_dropped(taken[1])
            superseded += 1
        self.commands += 1 + superseded
        # and the newest joint state: those that arrived meanwhile wait behind this callback
        self._take_joint_states()
        if superseded:
            self.superseded += superseded
            self._log_throttled(
                'warning', f'commands arrive faster than they are governed (last step '
                           f'{_float(self.step_ms_last)} ms): governing the newest, '
                           f'{superseded} superseded ({self.superseded} of {self.commands} '
                           'in all)',
                key='superseded')
        self._govern(msg)

    def _take_command(self):
        """Return the next (command, info) waiting on ``~/cmd_in``, or None at once."""
        with self.cmd_sub.handle:
            return self.cmd_sub.handle.take_message(self.msg_type, self.cmd_sub.raw)

    def _count_dropped(self, info) -> None:
        """
        Count the commands skipped before this one in its publisher's sequence numbers.

        Sequence numbers are per publisher and the message info does not say which, so gaps are
        counted only while ``~/cmd_in`` has one publisher (a twist_mux or a teleop node upstream,
        as usual); with several, their numbers interleave and nothing is counted.
        """
        sequence = info.get('publication_sequence_number') if info else None
        if not sequence or self.sources != 1:
            self.last_sequence = None
            return
        last, self.last_sequence = self.last_sequence, sequence
        if last is not None and sequence > last + 1:
            self.dropped += sequence - last - 1
            self._log_throttled('warning', f'{sequence - last - 1} commands never reached the '
                                           f'node ({self.dropped} in all): its ~/cmd_in queue '
                                           'was full, or they were lost on the way',
                                key='dropped')

    def _take_joint_states(self) -> None:
        """Take every joint state waiting on ``joint_states``, in order, without waiting."""
        while True:
            with self.joint_sub.handle:
                taken = self.joint_sub.handle.take_message(JointState, self.joint_sub.raw)
            if taken is None:
                return
            self._on_joint_state(taken[0])

    def _govern(self, msg) -> None:
        """
        Govern one command and publish its output and limit, timing ``Governor.step``.

        :param msg: the command (Twist, or TwistStamped with ``stamped``)
        """
        twist = msg.twist if self.config.stamped else msg
        command = (twist.linear.x, twist.linear.y, twist.linear.z,
                   twist.angular.x, twist.angular.y, twist.angular.z)
        clock = self.get_clock().now()
        now = clock.nanoseconds * 1e-9
        self.last_command_time = now
        self.timed_out = False
        if self.config.single_source and self.sources > 1:
            result = zero(ERROR, f'{MANY_SOURCES} ({self.sources} publishers on '
                                 f'{self.cmd_sub.topic_name})')
        elif self.config.stamped and msg.header.frame_id and \
                msg.header.frame_id != self.config.command_frame:
            result = zero(ERROR, f'command in frame {msg.header.frame_id!r}, expected '
                                 f'{self.config.command_frame!r}')
        else:
            q, why = self.monitor.latest(now)
            start = time.perf_counter()
            result = self.governor.step(q, command, why)
            self.step_ms_last = (time.perf_counter() - start) * 1e3
            self.step_ms_max = max(self.step_ms_max, self.step_ms_last)
        # the command's stamp, or the instant it was governed at: the time the joint state's
        # age was judged by, so that a recording shows which state each output could use
        stamp = msg.header.stamp if self.config.stamped else None
        self._publish(result, stamp if stamp is not None and (stamp.sec or stamp.nanosec)
                      else clock.to_msg())

    def _monitor_motion(self) -> None:
        """
        Predict the braked stop of the arm's present motion and publish ``~/stop_margin``.

        From the newest fresh joint state that carries velocities for every governed joint, once
        per joint state at most. /diagnostics goes to ERROR while that motion could not be
        stopped within the limits (and back once it can, or when the velocities stop coming).
        """
        q, _ = self.monitor.latest(self._now())
        qdot = self.monitor.qdot
        if q is None or qdot is None:
            if self.motion is not None:
                self.motion = None
                self._publish_diagnostics()
            return
        if self.motion_stamp == self.monitor.receipt:
            return
        self.motion_stamp = self.monitor.receipt
        before = self.motion.level if self.motion is not None else OK
        try:
            self.motion = self.governor.stop_margin(q, qdot)
        except Exception as err:  # the monitor must not take the node down: it reports
            self.motion = StopMargin(*([math.nan] * 7), level=ERROR,
                                     reason=f'internal error: {type(err).__name__}: {err}')
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=STOP_MARGIN_LABEL,
                                              size=len(STOP_MARGIN_FIELDS),
                                              stride=len(STOP_MARGIN_FIELDS))]
        msg.data = self.motion.values()
        self.margin_pub.publish(msg)
        if self.motion.level == ERROR:
            self._log_throttled('error', f'motion monitor: {self.motion.reason}', key='motion')
        if self.motion.level != before:
            self._publish_diagnostics()

    def _publish_markers(self) -> None:
        """
        Publish ``~/markers``: zones, payload box, twists and stop envelope, in the base frame.

        Nothing while there is no fresh joint state. The array starts with a DELETEALL, so
        shapes that are gone (a zone removed at run time) leave RViz too.
        """
        q, _ = self.monitor.latest(self._now())
        if q is None:
            return
        cfg = self.config
        state = self.governor.arm.state(q)
        last = self.last
        travel = math.nan
        if self.motion is not None:
            travel = self.motion.travel_m
        elif last.estimate is not None and last.estimate.stop is not None:
            travel = last.estimate.stop.distance
        shapes = scene(cfg, state.tip_in_base, state.rot_base_command @ state.rot_tool_command.T,
                       state.rot_base_command, last.twist, last.max_safe, travel)
        stamp = self.get_clock().now().to_msg()
        markers = [Marker(action=Marker.DELETEALL)]
        counts = {}
        for shape in shapes:
            marker = Marker(ns=shape.ns, id=counts.get(shape.ns, 0),
                            type=_MARKER_TYPES[shape.kind], action=Marker.ADD, text=shape.name)
            counts[shape.ns] = marker.id + 1
            marker.header.frame_id = cfg.base_frame
            marker.header.stamp = stamp
            (marker.pose.position.x, marker.pose.position.y,
             marker.pose.position.z) = shape.position
            (marker.pose.orientation.x, marker.pose.orientation.y, marker.pose.orientation.z,
             marker.pose.orientation.w) = shape.orientation
            marker.scale.x, marker.scale.y, marker.scale.z = shape.size
            marker.color = ColorRGBA(r=shape.colour[0], g=shape.colour[1], b=shape.colour[2],
                                     a=shape.colour[3])
            marker.points = [Point(x=p[0], y=p[1], z=p[2]) for p in shape.points]
            markers.append(marker)
        self.marker_pub.publish(MarkerArray(markers=markers))

    def _watchdog(self) -> None:
        """
        Publish one zero once no command has come for ``command_timeout``.

        A command may be waiting while the timer fires at the same time (the executor runs
        timers first after a long step, or after the process waited for a CPU): that command is
        governed instead, so a stream that merely arrived late is not cut by a spurious zero.
        """
        if self.timed_out or self.last_command_time is None:
            return
        clock = self.get_clock().now()
        if clock.nanoseconds * 1e-9 - self.last_command_time > self.config.command_timeout:
            waiting = self._take_command()
            if waiting is not None:
                self._on_command(*waiting)
                return
            self.timed_out = True
            self._publish(zero(OK, f'no command for {self.config.command_timeout:g} s'),
                          clock.to_msg())

    def _publish(self, result: Governed, stamp=None) -> None:
        """Publish an output and its limit, stamped with the command's stamp or the given time."""
        if stamp is None:
            stamp = self.get_clock().now().to_msg()
        out = self.msg_type()
        twist = out.twist if self.config.stamped else out
        if self.config.stamped:
            out.header.stamp = stamp
            out.header.frame_id = self.config.command_frame
        _fill(twist, result.twist)
        self.cmd_pub.publish(out)
        limit = TwistStamped()
        limit.header.stamp = stamp
        limit.header.frame_id = self.config.command_frame
        _fill(limit.twist, result.max_safe)
        self.limit_pub.publish(limit)
        changed = result.level != self.last.level or result.reason != self.last.reason
        self.last = result
        if result.level == ERROR:
            self._log_throttled('error', f'output zeroed: {result.reason}')
        if changed and result.level != self.last_published_level:
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        result = self.last
        cfg = self.config
        motion = self.motion
        level = result.level
        message = f'{LEVEL_NAMES[result.level]}: {result.reason}'
        if motion is not None and motion.level == ERROR:
            level = ERROR
            message = f'ERROR: motion monitor: {motion.reason}; output {message}'
        status = DiagnosticStatus()
        status.level = bytes([level])
        status.name = DIAGNOSTIC_NAME
        status.hardware_id = f'{cfg.base_frame}->{cfg.tool_frame}'
        status.message = message
        est = result.estimate
        values = {
            'mode': cfg.mode,
            'reason': result.reason,
            'scale': _float(result.scale),
            'binding': result.binding,
            'v_max_m_s': _float(result.v_max),
            'w_max_rad_s': _float(result.w_max),
            'allowed_linear_m_s': _float(math.hypot(*result.max_safe[:3])),
            'allowed_angular_rad_s': _float(math.hypot(*result.max_safe[3:])),
            'f_max_n': _float(est.f_max) if est else 'nan',
            't_max_n_m': _float(est.t_max) if est else 'nan',
            'estimator': cfg.estimator,
            # braked_stop: the parameter set of the declared tolerance box that bound the speed
            'bound_by': est.bound_by if est and est.bound_by else '',
            'stop_time_s': _float(est.stop.time) if est and est.stop else 'nan',
            'stop_distance_m': _float(cfg.stop_distance),
            'stop_angle_rad': _float(cfg.stop_angle),
            'commands': str(self.commands),
            'commands_superseded': str(self.superseded),
            'commands_dropped': str(self.dropped),
            'step_ms_last': _float(self.step_ms_last),
            'step_ms_max': _float(self.step_ms_max),
            'limit': est.limit if est and est.limit else '',
            'motion': 'no joint velocities' if motion is None else motion.reason,
            'safety_checksum': self.checksum,
            'expected_safety_checksum': cfg.expected_safety_checksum,
            'tuning': cfg.tuning,
            'single_source': str(cfg.single_source).lower(),
            'command_sources': str(self.cmd_sub.get_publisher_count()),
        }
        if motion is not None:
            values.update({f'motion_{name}': _float(value)
                           for name, value in zip(STOP_MARGIN_FIELDS, motion.values())})
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self.diag_pub.publish(array)
        self.last_published_level = level
        self.step_ms_max = -math.inf


def settle_heap() -> None:
    """
    Keep the garbage collector off everything that exists once the node is warm.

    numba, pinocchio and rclpy leave about 125,000 long-lived objects on the heap, and a full
    collection walks them all: 80 ms, measured inside the node during a replay of the bundled
    session, a stall that no command may wait for. Frozen, they stay where they are (reference
    counting still frees what they drop) and a full collection walks only what came after.
    """
    gc.collect()
    gc.freeze()


def main(args=None):
    """
    Run the rate governor node; exit 0 on SIGINT or SIGTERM, at whatever moment it comes.

    The signals are taken by :mod:`.signals` (the ``rate_governor`` executable installs them
    before its imports, :mod:`.entry`): before the node spins a signal ends the start-up (but
    never inside the Python code a compiled kernel's wrapper calls), while it spins the spin
    ends, and then this thread alone destroys the node and shuts rclpy down.
    """
    if not signals.installed():
        signals.install()
    node = None
    code = 0
    secured = os.environ.get('ROS_SECURITY_ENABLE', '').lower() == 'true'
    if secured and os.environ.get('ROS_SECURITY_STRATEGY', '') != 'Enforce':
        # Permissive runs without security when the enclave is missing: this node runs under
        # security or not at all
        print('rate_governor: cannot start: DDS security was asked for (ROS_SECURITY_ENABLE='
              f'true) with ROS_SECURITY_STRATEGY={os.environ.get("ROS_SECURITY_STRATEGY", "")!r}'
              ', which runs without security when the enclave is missing: set it to Enforce '
              '(docs/security.md)', file=sys.stderr)
        return 1
    try:
        signals.init(args=args)
        node = RateGovernorNode()
        settle_heap()
        signals.spin(node)
        if signals.received():
            node.get_logger().info(f'{signals.received()[0]}: stopping')
    except Exception as err:  # what a signal interrupts can raise anything
        interrupted = signals.caused(err)
        signals.stopping()
        if interrupted:
            print(f'rate_governor: {signals.received()[0]} during start-up: stopping',
                  file=sys.stderr)
        elif isinstance(err, (ParameterError, ModelError, ParameterException)):
            # ParameterException: an override of the wrong type (rclpy's check)
            print(f'rate_governor: cannot start: {err}', file=sys.stderr)
            code = 1
        elif isinstance(err, RCLError) and secured:
            # ROS_SECURITY_ENABLE asked for DDS security and rcl or the DDS could not set it up
            print(f'rate_governor: cannot start: DDS security was asked for '
                  f'(ROS_SECURITY_ENABLE=true) but cannot be set up, and the governor does not '
                  f'run without it (docs/security.md): {err}', file=sys.stderr)
            code = 1
        else:
            raise
    finally:
        signals.stopping()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        # The interpreter's exit collects the heap's cycles: over 300,000 objects once numba,
        # pinocchio and rclpy are loaded, up to 3 s on a loaded 2-core machine (py-spy: the
        # main thread in gc_collect_main, no Python frame left), when the start-up was
        # interrupted before settle_heap. Frozen, the heap is not walked.
        gc.freeze()
    return code


if __name__ == '__main__':
    sys.exit(main())
