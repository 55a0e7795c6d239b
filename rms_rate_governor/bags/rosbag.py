"""
rosbag2 files through ``rosbags``: writing MCAP bags, reading sqlite3 or MCAP bags.

Messages are handled as CDR bytes, the form rclpy publishes and receives raw, so a replay sends
exactly what the bag holds. ``rosbags`` writes a ``metadata.yaml`` of rosbag2 version 9 (Jazzy),
which ``ros2 bag info`` and ``ros2 bag play`` read.

Layer: bags (rosbag2 tools; uses the core).
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, \
    QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_ZERO = QosTime(0, 0)
_INFINITE = QosTime(9223372036, 854775807)


def qos(reliable: bool = True, depth: int = 10, transient_local: bool = False) -> Qos:
    """Return a rosbag2 QoS profile record (as ``ros2 bag record`` writes them)."""
    return Qos(QosHistory.KEEP_LAST, depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False)


@dataclass(frozen=True)
class BagMessage:
    """
    One message of a bag.

    :param topic: topic name
    :param msgtype: ``pkg/msg/Type``
    :param timestamp: log time [ns]
    :param data: CDR bytes
    """

    topic: str
    msgtype: str
    timestamp: int
    data: bytes


class BagWriter:
    """
    Write an MCAP rosbag2 bag; topics are added on first use.

    :param path: the bag directory to create (must not exist)
    :param qos_by_topic: QoS to record per topic (default: reliable, depth 10)
    :param compress: zstd-compress each message
    """

    def __init__(self, path: str, qos_by_topic: Optional[Dict[str, Qos]] = None,
                 compress: bool = False):
        self.writer = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
        if compress:
            from rosbags.rosbag2 import CompressionFormat, CompressionMode
            self.writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
        self.qos_by_topic = dict(qos_by_topic or {})
        self.connections = {}
        self.writer.open()

    def write(self, topic: str, msgtype: str, timestamp: int, data: bytes) -> None:
        """Write one CDR message at ``timestamp`` [ns]."""
        conn = self.connections.get(topic)
        if conn is None:
            conn = self.writer.add_connection(
                topic, msgtype, typestore=TYPESTORE,
                offered_qos_profiles=[self.qos_by_topic.get(topic, qos())])
            self.connections[topic] = conn
        self.writer.write(conn, int(timestamp), bytes(data))

    def write_message(self, topic: str, msgtype: str, timestamp: int, message) -> None:
        """Serialize a ``rosbags`` message object and write it."""
        self.write(topic, msgtype, timestamp, TYPESTORE.serialize_cdr(message, msgtype))

    def close(self) -> None:
        """Close the bag and write its metadata."""
        self.writer.close()

    def __enter__(self):
        """Return the writer."""
        return self

    def __exit__(self, *exc):
        """Close the bag."""
        self.close()


def read_bag(path: str, topics: Optional[Sequence[str]] = None) -> Iterator[BagMessage]:
    """
    Yield the messages of a rosbag2 bag (sqlite3 or MCAP) in log-time order.

    :param path: the bag directory
    :param topics: only these topics (default: all)
    """
    with AnyReader([Path(path)], default_typestore=TYPESTORE) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, timestamp, data in reader.messages(connections=conns):
            yield BagMessage(conn.topic, conn.msgtype, timestamp, bytes(data))


def bag_topics(path: str) -> List[Tuple[str, str, int]]:
    """Return ``(topic, msgtype, count)`` of every topic of a bag."""
    with AnyReader([Path(path)], default_typestore=TYPESTORE) as reader:
        counts: Dict[Tuple[str, str], int] = {}
        for conn in reader.connections:
            key = (conn.topic, conn.msgtype)
            counts[key] = counts.get(key, 0) + conn.msgcount
    return sorted((t, m, n) for (t, m), n in counts.items())


def deserialize(message: BagMessage):
    """Return the ``rosbags`` message object of a bag message."""
    return TYPESTORE.deserialize_cdr(message.data, message.msgtype)
