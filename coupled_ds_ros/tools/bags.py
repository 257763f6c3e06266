"""rosbag2 files with the pure-Python ``rosbags`` package: write raw topics, read PoseStamped series.

Writing: :class:`BagWriter` takes CDR bytes (as rclpy serialises them, or as a ``raw=True``
subscription delivers them) and stores them with the type definitions of ROS 2 Jazzy (rosbags'
built-in ``ROS2_JAZZY`` typestore), so ``ros2 bag info/play``, Foxglove and PlotJuggler read the
bag. Storage ``mcap`` (default) or ``sqlite3``. :class:`TopicRecorder` subscribes a node to a set
of topics with ``raw=True`` (no deserialisation in the callback) and only appends to a list; the
bag is written by :meth:`TopicRecorder.flush` (at the end, or from a timer), so a control loop
sharing the executor pays a few µs per message.

Reading: :func:`read_poses` returns ``(t, x, q)`` (s, m, scalar-first quaternions) of one
``geometry_msgs/msg/PoseStamped`` topic of a bag directory (sqlite3 or mcap: the storage is read
from ``metadata.yaml``); the header stamp is the time, or the bag's receive time where it is zero.
:func:`pose_frame_id` gives the frame the poses are in (``header.frame_id``).
rclpy is not needed for reading.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

STORAGES = ("mcap", "sqlite3")
#: rosbag2 metadata version written (9 = ROS 2 Jazzy).
BAG_VERSION = 9
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"


class BagError(ValueError):
    """A bag that cannot be read or written, with the reason (and the path)."""


@functools.cache
def typestore() -> Any:
    """rosbags' built-in ROS 2 Jazzy typestore (geometry_msgs, sensor_msgs, std_msgs, visualization_msgs, …)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def ros_type_name(msg_type: Any) -> str:
    """rclpy message class (or instance) → ``pkg/msg/Name`` (``geometry_msgs/msg/PoseStamped``)."""
    cls = msg_type if isinstance(msg_type, type) else type(msg_type)
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


class BagWriter:
    """A rosbag2 directory being written (``path`` must not exist yet). Thread-safe ``write``."""

    def __init__(self, path: str | Path, storage: str = "mcap") -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        if storage not in STORAGES:
            raise BagError(f"unknown bag storage {storage!r}; choose from {', '.join(STORAGES)}")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: already exists (rosbag2 writes a new directory)")
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=plugin)
        self._writer.open()
        self._connections: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare ``topic`` of type ``pkg/msg/Name`` (must be in the Jazzy typestore)."""
        if topic in self._connections:
            return
        if msgtype not in typestore().types:
            raise BagError(f"message type {msgtype} is not in rosbags' ROS 2 Jazzy typestore")
        with self._lock:
            self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=typestore())
            self.counts[topic] = 0

    def write(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """One CDR-serialised message of a declared topic at ``stamp_ns`` (ns since the epoch)."""
        with self._lock:
            self._writer.write(self._connections[topic], int(stamp_ns), data)
            self.counts[topic] += 1

    def write_message(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """An rclpy message (serialised here); the topic is declared on first use."""
        from rclpy.serialization import serialize_message

        self.add_topic(topic, ros_type_name(msg))
        self.write(topic, stamp_ns, serialize_message(msg))

    def close(self) -> None:
        with self._lock:
            if not self.closed:
                self._writer.close()
                self.closed = True

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class TopicRecorder:
    """Records topics seen by ``node`` into a :class:`BagWriter`.

    Args:
        node: the node that subscribes (its executor runs the callbacks).
        writer: the open bag.
        topics: ``(topic, rclpy message class)`` pairs.
        qos: subscription QoS (default best-effort keep-last 100: matches reliable publishers too).

    Callbacks only append ``(topic, receive time ns, bytes)`` to a list; :meth:`flush` writes them.
    """

    def __init__(self, node: Any, writer: BagWriter, topics: Iterable[tuple[str, Any]], qos: Any = None) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.node = node
        self.writer = writer
        self._pending: list[tuple[str, int, bytes]] = []
        self._lock = threading.Lock()
        qos = qos or QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._subs = []
        for topic, msg_type in topics:
            writer.add_topic(topic, ros_type_name(msg_type))
            self._subs.append(node.create_subscription(msg_type, topic, self._callback(topic), qos, raw=True))

    def _callback(self, topic: str) -> Any:
        clock = self.node.get_clock()
        pending = self._pending

        def on_message(data: bytes) -> None:
            pending.append((topic, clock.now().nanoseconds, data))  # list.append is atomic under the GIL

        return on_message

    @property
    def pending(self) -> int:
        return len(self._pending)

    def flush(self) -> int:
        """Write every message received so far; returns how many."""
        with self._lock:
            batch, self._pending[:] = list(self._pending), []
            for topic, stamp_ns, data in batch:
                self.writer.write(topic, stamp_ns, data)
        return len(batch)

    def close(self) -> None:
        """Flush, stop subscribing and close the bag."""
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs = []
        self.flush()
        self.writer.close()


# ------------------------------------------------------------------------------------- reading


def _open_reader(path: str | Path) -> Any:
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not path.is_dir() or not (path / "metadata.yaml").is_file():
        raise BagError(f"{path}: not a rosbag2 directory (no metadata.yaml)")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises its own ReaderError (and yaml / sqlite errors)
        raise BagError(f"{path}: cannot open the bag: {exc}") from exc
    return reader


def bag_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """``{topic: (message type, message count)}`` of a bag."""
    reader = _open_reader(path)
    try:
        return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
    finally:
        reader.close()


def read_messages(path: str | Path, topic: str) -> list[tuple[int, Any]]:
    """``[(receive time ns, rosbags message)]`` of one topic, in bag order."""
    reader = _open_reader(path)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            available = ", ".join(f"{c.topic} ({c.msgtype})" for c in reader.connections) or "none"
            raise BagError(f"{path}: no topic {topic!r}; topics in the bag: {available}")
        ts = typestore()
        return [(t, ts.deserialize_cdr(raw, c.msgtype)) for c, t, raw in reader.messages(connections=conns)]
    finally:
        reader.close()


def read_poses(path: str | Path, topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t (N,) s, x (N, 3) m, q (N, 4) scalar-first)`` of a PoseStamped topic, sorted by time.

    Time is the header stamp; where it is zero (some bridges), the bag's receive time.
    """
    messages = read_messages(path, topic)
    if messages and messages[0][1].__msgtype__ != POSE_STAMPED:
        raise BagError(f"{path}: topic {topic} is {messages[0][1].__msgtype__}, expected {POSE_STAMPED}")
    n = len(messages)
    t, x, q = np.empty(n), np.empty((n, 3)), np.empty((n, 4))
    for i, (recv_ns, m) in enumerate(messages):
        stamp = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        t[i] = stamp if stamp > 0 else recv_ns * 1e-9
        p, o = m.pose.position, m.pose.orientation
        x[i] = (p.x, p.y, p.z)
        q[i] = (o.w, o.x, o.y, o.z)
    order = np.argsort(t, kind="stable")
    return t[order], x[order], q[order]


def pose_frame_id(path: str | Path, topic: str) -> str:
    """The ``header.frame_id`` of a PoseStamped topic's messages (the frame its poses are in).

    Raises:
        BagError: the messages name more than one frame (listed), or the topic has no message.
    """
    frames = sorted({m.header.frame_id for _, m in read_messages(path, topic)})
    if not frames:
        raise BagError(f"{path}: topic {topic} has no message")
    if len(frames) > 1:
        raise BagError(f"{path}: topic {topic} has poses in several frames ({', '.join(map(repr, frames))})")
    return frames[0]


def write_poses(
    path: str | Path, topic: str, t: np.ndarray, x: np.ndarray, q: np.ndarray, frame_id: str = "world",
    storage: str = "mcap",
) -> Path:
    """Write a PoseStamped series (t s, x m, q scalar-first) as a bag, without rclpy (tests, tools)."""
    ts = typestore()
    PoseStamped = ts.types["geometry_msgs/msg/PoseStamped"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Pose = ts.types["geometry_msgs/msg/Pose"]
    Point = ts.types["geometry_msgs/msg/Point"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
    with BagWriter(path, storage) as bag:
        bag.add_topic(topic, POSE_STAMPED)
        for ti, xi, qi in zip(np.asarray(t, float), np.asarray(x, float), np.asarray(q, float), strict=True):
            ns = int(np.rint(ti * 1e9))
            msg = PoseStamped(
                Header(Time(ns // 1_000_000_000, ns % 1_000_000_000), frame_id),
                Pose(Point(*map(float, xi)), Quaternion(float(qi[1]), float(qi[2]), float(qi[3]), float(qi[0]))),
            )
            bag.write(topic, ns, ts.serialize_cdr(msg, POSE_STAMPED))
    return Path(path)
