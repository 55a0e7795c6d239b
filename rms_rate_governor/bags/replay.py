"""
``rms_bag_replay``: play a rosbag2 bag into the live graph and record chosen topics.

The bag (sqlite3 or MCAP) is played with its recorded timing, divided by ``--rate``. With
``--clock`` the bag's time is published on ``/clock`` (at ``--clock-hz`` and before every
message), so nodes with ``use_sim_time`` run on the bag's time base. If playback falls behind
(a busy machine), the schedule shifts instead of sending a burst (``--max-lag``). Played
messages are
published as the CDR bytes the bag holds. Before playing, the tool waits until every played
topic has a subscriber and every recorded topic a publisher, so no message is lost to discovery.

Recorded topics go to a new MCAP bag, stamped with the bag time at receipt, so the recording
shares the played bag's time base; recording goes on for ``--tail`` seconds after the last
message.

Layer: bags (rosbag2 tools; uses the core).
"""

import argparse
import importlib
import queue
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from .rosbag import bag_topics, BagWriter, qos as bag_qos, read_bag

_PLAY_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
_RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
# a latched topic (~/safety_config, robot_description) is recorded as ros2 bag record does:
# transient local, so the message published before the recording started reaches it too
_LATCHED_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)


def message_class(msgtype: str):
    """Return the rclpy message class of ``pkg/msg/Type``."""
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def parse_remaps(remaps: Sequence[str]) -> Dict[str, str]:
    """Return ``{from: to}`` of ``FROM:=TO`` strings."""
    out = {}
    for item in remaps:
        if ':=' not in item:
            raise ValueError(f'remap {item!r} is not FROM:=TO')
        src, dst = item.split(':=', 1)
        out[src] = dst
    return out


class BagClock:
    """
    Bag time as a function of wall time, once playing has started; never goes backward.

    Shifting the schedule (:meth:`shift`) after a stall holds the bag time until the new
    schedule catches up with what was already shown, so /clock and the recording stay monotonic.
    """

    def __init__(self, first_ns: int, rate: float):
        self.first_ns = first_ns
        self.rate = rate
        self.wall_start: Optional[float] = None
        self.last_ns = first_ns
        self.lock = threading.Lock()

    def start(self) -> None:
        """Start the bag clock now."""
        self.wall_start = time.monotonic()

    def shift(self, seconds: float) -> None:
        """Delay the schedule by ``seconds`` of wall time."""
        with self.lock:
            self.wall_start += seconds

    def now_ns(self) -> Optional[int]:
        """Return the bag time now [ns], or None before the start."""
        if self.wall_start is None:
            return None
        with self.lock:
            value = self.first_ns + int((time.monotonic() - self.wall_start) * self.rate * 1e9)
            self.last_ns = max(self.last_ns, value)
            return self.last_ns

    def wall_of(self, bag_ns: int) -> float:
        """Return the monotonic wall time at which bag time ``bag_ns`` is due."""
        return self.wall_start + (bag_ns - self.first_ns) / (self.rate * 1e9)


class Recorder(Node):
    """
    Subscribes raw to the recorded topics and writes what arrives, at bag time.

    What arrives before the bag clock starts is not recorded, but for a latched topic's: that
    is the state in force when the recording began (the governor's ~/safety_config), written
    at the bag's first instant.

    :param writer: the output bag
    :param clock: the bag clock (messages before the start are not recorded)
    """

    def __init__(self, writer: BagWriter, clock: BagClock):
        super().__init__('rms_bag_recorder')
        self.writer = writer
        self.clock = clock
        self.lock = threading.Lock()
        self.counts: Dict[str, int] = {}
        self.subs = []
        self.latched = set()

    def record(self, topic: str, msgtype: str, latched: bool = False) -> None:
        """Start recording ``topic`` of type ``msgtype`` (transient local when ``latched``)."""
        self.counts[topic] = 0
        if latched:
            self.latched.add(topic)
        self.subs.append(self.create_subscription(
            message_class(msgtype), topic,
            lambda data, t=topic, m=msgtype: self._on_message(t, m, data),
            _LATCHED_QOS if latched else _RECORD_QOS, raw=True))

    def _on_message(self, topic: str, msgtype: str, data: bytes) -> None:
        stamp = self.clock.now_ns()
        if stamp is None and topic in self.latched:
            stamp = self.clock.first_ns
        if stamp is None:
            return
        with self.lock:
            self.writer.write(topic, msgtype, stamp, data)
            self.counts[topic] += 1


def replay(bag: str, rate: float = 1.0, clock: bool = True, clock_hz: float = 100.0,
           remaps: Optional[Dict[str, str]] = None, record: Optional[str] = None,
           topics: Sequence[str] = (), wait_timeout: float = 30.0, tail: float = 1.0,
           max_lag: float = 0.05, log=print) -> Dict[str, object]:
    """
    Play ``bag`` and optionally record ``topics`` to ``record``; return counts.

    When playback falls more than ``max_lag`` [s, wall] behind its schedule, the schedule is
    shifted by the delay (counted in ``delays``) instead of catching up with a burst; 0 turns
    this off (late messages then go out at once, as ``ros2 bag play`` does). rclpy must be
    initialised.
    """
    remaps = remaps or {}
    played = [(t, m, n) for t, m, n in bag_topics(bag)]
    if not played:
        raise ValueError(f'{bag} has no messages')
    first_ns = next(read_bag(bag)).timestamp
    bag_clock = BagClock(first_ns, rate)
    player = Node('rms_bag_replay')
    pubs: Dict[str, object] = {}
    for topic, msgtype, _ in played:
        pubs[topic] = player.create_publisher(message_class(msgtype), remaps.get(topic, topic),
                                              _PLAY_QOS)
    clock_pub = player.create_publisher(Clock, '/clock', 10) if clock else None
    writer = recorder = None
    executor = SingleThreadedExecutor()
    spin_thread = None
    stop = threading.Event()
    try:
        deadline = time.monotonic() + wait_timeout
        if record:
            types = _wait_for_types(player, topics, deadline)
            latched = {t for t in topics if any(
                info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                for info in player.get_publishers_info_by_topic(t))}
            writer = BagWriter(record, {t: bag_qos(transient_local=t in latched)
                                        for t in topics})
            recorder = Recorder(writer, bag_clock)
            for topic in topics:
                recorder.record(topic, types[topic], topic in latched)
            executor.add_node(recorder)
            spin_thread = threading.Thread(target=_spin, args=(executor, stop), daemon=True)
            spin_thread.start()
        _wait_for_matches(player, pubs, topics, deadline)
        if recorder is not None:
            _wait_for_latched(recorder, deadline)
        time.sleep(0.2)
        log(f'playing {bag} ({sum(n for *_, n in played)} messages) at rate {rate:g}')
        bag_clock.start()
        next_clock = 0.0
        period = 1.0 / clock_hz
        count = 0
        delays = 0
        for msg in _prefetched(bag, stop):
            due = bag_clock.wall_of(msg.timestamp)
            late = time.monotonic() - due
            if max_lag > 0.0 and late > max_lag:
                # Fell behind (the machine was busy): shift the schedule rather than send a
                # burst, so the messages keep their recorded spacing.
                bag_clock.shift(late)
                due += late
                delays += 1
            while True:
                now = time.monotonic()
                if clock_pub and now >= next_clock:
                    _publish_clock(clock_pub, bag_clock.now_ns())
                    next_clock = now + period
                if now >= due:
                    break
                time.sleep(min(due - now, max(0.0, next_clock - now)) if clock_pub
                           else due - now)
            if clock_pub:
                _publish_clock(clock_pub, bag_clock.now_ns())
            pubs[msg.topic].publish(msg.data)
            count += 1
        end = time.monotonic() + tail
        while time.monotonic() < end:
            if clock_pub:
                _publish_clock(clock_pub, bag_clock.now_ns())
            time.sleep(period)
        result = {'played': count, 'recorded': {}, 'delays': delays}
        if recorder:
            with recorder.lock:
                result['recorded'] = dict(recorder.counts)
        return result
    finally:
        stop.set()
        if spin_thread:
            spin_thread.join(5.0)
        if recorder:
            executor.remove_node(recorder)
            recorder.destroy_node()
        if writer:
            writer.close()
        player.destroy_node()


def _prefetched(bag: str, stop: threading.Event, depth: int = 2000):
    """Yield the bag's messages, read ahead by a thread (loading a chunk takes tens of ms)."""
    items: queue.Queue = queue.Queue(maxsize=depth)
    done = object()

    def reader():
        try:
            for msg in read_bag(bag):
                while not stop.is_set():
                    try:
                        items.put(msg, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
        finally:
            items.put(done)

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    while True:
        msg = items.get()
        if msg is done:
            return
        yield msg


def _spin(executor, stop: threading.Event) -> None:
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.05)


def _publish_clock(pub, stamp_ns: int) -> None:
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    pub.publish(msg)


def _wait_for_types(node: Node, topics: Sequence[str], deadline: float) -> Dict[str, str]:
    while True:
        graph = dict(node.get_topic_names_and_types())
        types = {t: graph[t][0] for t in topics if graph.get(t)}
        if len(types) == len(topics):
            return types
        if time.monotonic() > deadline:
            missing = sorted(set(topics) - set(types))
            raise TimeoutError(f'no publisher of {missing} appeared')
        time.sleep(0.05)


def _wait_for_latched(recorder: Recorder, deadline: float) -> None:
    # the state in force when the recording began is in the bag before the first message played
    while True:
        with recorder.lock:
            missing = sorted(t for t in recorder.latched if recorder.counts[t] == 0)
        if not missing:
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f'latched topics whose message never came: {missing}')
        time.sleep(0.05)


def _wait_for_matches(node: Node, pubs: Dict[str, object], topics: Sequence[str],
                      deadline: float) -> None:
    # A played topic that is also recorded needs a subscriber besides the recorder.
    while True:
        unmatched = [p.topic_name for p in pubs.values()
                     if p.get_subscription_count() < 1 + (p.topic_name in topics)]
        silent = [t for t in topics if node.count_publishers(t) == 0]
        if not unmatched and not silent:
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f'played topics without subscribers: {unmatched}; recorded '
                               f'topics without publishers: {silent}')
        time.sleep(0.05)


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser."""
    parser = argparse.ArgumentParser(prog='rms_bag_replay', description=__doc__.split('\n')[1])
    parser.add_argument('bag', help='rosbag2 directory (sqlite3 or MCAP)')
    parser.add_argument('--rate', type=float, default=1.0, help='playback rate factor')
    parser.add_argument('--clock', action=argparse.BooleanOptionalAction, default=True,
                        help='publish the bag time on /clock (default: yes)')
    parser.add_argument('--clock-hz', type=float, default=100.0)
    parser.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                        help='remap a played topic (repeatable)')
    parser.add_argument('--record', metavar='OUT', help='record to this new MCAP bag')
    parser.add_argument('--topics', nargs='*', default=[], help='topics to record')
    parser.add_argument('--wait-timeout', type=float, default=30.0,
                        help='how long to wait for subscribers and publishers [s]')
    parser.add_argument('--tail', type=float, default=1.0,
                        help='recording time after the last message [s, wall]')
    parser.add_argument('--max-lag', type=float, default=0.05,
                        help='shift the schedule when this far behind [s, wall]; 0: catch up')
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Run ``rms_bag_replay``."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    ros_args: List[str] = []
    if '--ros-args' in args_in:
        k = args_in.index('--ros-args')
        args_in, ros_args = args_in[:k], args_in[k:]
    args = build_parser().parse_args(args_in)
    if args.record and not args.topics:
        print('rms_bag_replay: --record needs --topics', file=sys.stderr)
        return 2
    rclpy.init(args=['rms_bag_replay'] + ros_args)
    try:
        result = replay(args.bag, args.rate, args.clock, args.clock_hz,
                        parse_remaps(args.remap), args.record, args.topics, args.wait_timeout,
                        args.tail, args.max_lag)
        print(f'played {result["played"]} messages ({result["delays"]} schedule shifts); '
              f'recorded {result["recorded"]}', flush=True)
        return 0
    except (TimeoutError, ValueError) as err:
        print(f'rms_bag_replay: {err}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
