"""Reading and writing the two topics of a docking log as rosbag2 (sqlite3 or MCAP storage).

Reading goes through the ``rosbags`` library (pure Python, no ROS install): a bag is a rosbag2
directory (``metadata.yaml`` beside its storage files) or a single ``.mcap`` or ``.db3`` file.
The topics read are odometry (``nav_msgs/msg/Odometry``) and the commanded wrench
(``geometry_msgs/msg/Wrench`` or ``geometry_msgs/msg/WrenchStamped``); messages are decoded
with the message definitions built into ``rosbags`` (ROS 2 Humble's, which these types share
with every later distribution), never with definitions the bag carries.

A bag is untrusted input. Before ``rosbags`` opens it, its size is bounded (:class:`LogLimits`:
files, ``metadata.yaml``, message counts, duration, one message's size), a compressed rosbag2
(``compression_mode`` file or message) is refused, and every chunk of an MCAP file is
decompressed once here within its bound (``rosbags`` and most MCAP readers would allocate what
a chunk's header claims, or what a zstd frame declares, however large). Every problem is one
:class:`~asv.errors.DatasetError` line that starts with the bag's path.

Time: each message has two stamps, the bag's receive (log) time and, for ``Odometry`` and
``WrenchStamped``, its ``header.stamp``; :func:`read_log` returns both, in integer
nanoseconds.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from asv.errors import ConfigurationError, DatasetError
from asv.untrusted import read_text

ODOMETRY = "nav_msgs/msg/Odometry"
WRENCH = "geometry_msgs/msg/Wrench"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
WRENCH_TYPES = (WRENCH, WRENCH_STAMPED)
STORAGES = ("mcap", "sqlite3")
_SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}
_MCAP_COMPRESSIONS = ("", "zstd", "lz4")
_SHOWN_TOPICS = 8  # topics named in a "no such topic" message


@dataclass(frozen=True)
class LogLimits:
    """Bounds on one bag, checked before and while it is read."""

    max_bytes: int = 2 << 30  # all its files together (2 GiB)
    max_metadata_bytes: int = 1 << 20  # metadata.yaml
    max_messages: int = 1_000_000  # per topic (about 3 h of odometry at 100 Hz)
    max_duration_s: float = 3600.0  # first to last message of the two topics
    max_message_bytes: int = 1 << 16  # one Odometry is about 700 bytes, a wrench 100
    max_chunk_bytes: int = 64 << 20  # one MCAP chunk, decompressed
    max_files: int = 64  # storage files of one rosbag2 directory


@dataclass(frozen=True)
class Series:
    """One topic's messages in the order of the bag: stamps and decoded values."""

    topic: str
    msgtype: str
    header_ns: np.ndarray | None  # (n,) int64 header.stamp, None for a plain Wrench
    log_ns: np.ndarray  # (n,) int64, the bag's receive time
    values: np.ndarray  # (n, k) float64: Odometry x, y, qx, qy, qz, qw, u, v, r; wrench X, Y, N
    frame_ids: tuple[str, ...] = ()  # the distinct header frame ids (and child frame ids)

    def __len__(self) -> int:
        return len(self.log_ns)


@dataclass(frozen=True)
class RawLog:
    """The odometry and wrench topics of one bag."""

    path: Path
    odometry: Series
    wrench: Series
    topics: dict[str, str] = field(default_factory=dict)  # every topic of the bag: its type


# -------------------------------------------------------------------------------- reading
def read_log(
    path: str | Path,
    odometry_topic: str,
    wrench_topic: str,
    limits: LogLimits | None = None,
) -> RawLog:
    """Read and decode the odometry and wrench topics of the bag at ``path``.

    Raises
    ------
    DatasetError
        One line starting with the path: no such bag, too large, compressed, a damaged file,
        a missing topic (the bag's topics listed), a topic of another message type, too many
        messages, a log longer than the limit, a message that does not decode as its type.
    """
    limits = limits or LogLimits()
    path = Path(path)
    files = _storage_files(path, limits)
    for f in files:
        if f.suffix == ".mcap":
            check_mcap_chunks(f, limits)
    from rosbags.rosbag2 import Reader  # noqa: PLC0415 - a heavy import, only when reading
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

    store = get_typestore(Stores.ROS2_HUMBLE)
    try:
        with Reader(path) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            if reader.duration > limits.max_duration_s * 1e9 + 1:
                raise DatasetError(
                    f"{path}: the log spans {reader.duration / 1e9:.0f} s, more than "
                    f"{limits.max_duration_s:g} s; cut the docking out of it first "
                    "(rosbags-convert or ros2 bag convert with a time window)"
                )
            odom = _read_series(path, reader, store, odometry_topic, (ODOMETRY,), limits)
            wrench = _read_series(path, reader, store, wrench_topic, WRENCH_TYPES, limits)
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever a damaged bag makes rosbags raise
        why = f"{type(exc).__name__}: {exc}"
        raise DatasetError(f"{path}: not a readable rosbag2 ({why})") from None
    return RawLog(path, odom, wrench, topics)


def _storage_files(path: Path, limits: LogLimits) -> list[Path]:
    """The storage files of the bag at ``path``, after the size and compression checks."""
    if not path.exists():
        raise DatasetError(f"{path}: no such bag (a rosbag2 directory, .mcap or .db3 file)")
    if path.is_file():
        if path.suffix not in _SUFFIX.values():
            raise DatasetError(
                f"{path}: not a bag: give a rosbag2 directory (with metadata.yaml), a .mcap or a "
                ".db3 file"
            )
        files = [path]
    else:
        meta = path / "metadata.yaml"
        if not meta.is_file():
            raise DatasetError(f"{path}: no metadata.yaml (not a rosbag2 directory)")
        files = _metadata_files(path, meta, limits)
    total = 0
    for f in files:
        if not f.is_file():
            raise DatasetError(f"{path}: storage file {f.name} is missing")
        total += f.stat().st_size
    if total > limits.max_bytes:
        raise DatasetError(
            f"{path}: {total / 2**20:.0f} MiB of storage, more than {limits.max_bytes / 2**20:.0f} "
            "MiB; cut the docking out of the log first"
        )
    return files


def _metadata_files(path: Path, meta: Path, limits: LogLimits) -> list[Path]:
    """Storage files named by ``metadata.yaml``; refuses a compressed bag before rosbags
    would decompress it (its file mode writes the whole decompressed bag to a temporary
    directory when the reader opens)."""
    from ruamel.yaml import YAML  # noqa: PLC0415 - rosbags' own YAML reader
    from ruamel.yaml.error import YAMLError  # noqa: PLC0415

    try:
        text = read_text(meta, "metadata.yaml", limits.max_metadata_bytes)
    except ConfigurationError as exc:
        raise DatasetError(str(exc)) from None
    try:
        data = YAML(typ="safe").load(text)
        info = data["rosbag2_bagfile_information"]
        mode = str(info.get("compression_mode", "") or "").lower()
        names = info["relative_file_paths"]
        storage = info["storage_identifier"]
    except (YAMLError, KeyError, TypeError, AttributeError) as exc:
        raise DatasetError(f"{meta}: not a rosbag2 metadata file ({type(exc).__name__})") from None
    if mode not in ("", "none"):
        raise DatasetError(
            f"{path}: a compressed rosbag2 (compression_mode {mode}) is not read; decompress it "
            "first (ros2 bag decompress, or rosbags-convert)"
        )
    if storage not in STORAGES:
        raise DatasetError(f"{path}: storage {storage!r} unknown; known: {', '.join(STORAGES)}")
    if not isinstance(names, list) or not 1 <= len(names) <= limits.max_files:
        raise DatasetError(
            f"{meta}: relative_file_paths must list 1 to {limits.max_files} storage files"
        )
    # rosbags takes the last part of each name, in this directory; so do the checks.
    return [path / Path(str(n)).name for n in names]


def check_mcap_chunks(path: Path, limits: LogLimits) -> None:
    """Decompress every chunk of the MCAP file ``path`` within ``limits.max_chunk_bytes``.

    Refuses a record larger than the bound, a chunk whose compression is unknown, and a chunk
    that decompresses to more (or other) than its header says, without ever holding more than
    the bound.
    """
    from mcap.records import Chunk  # noqa: PLC0415
    from mcap.stream_reader import StreamReader  # noqa: PLC0415

    try:
        with open(path, "rb") as f:
            reader = StreamReader(f, emit_chunks=True, record_size_limit=limits.max_chunk_bytes)
            for record in reader.records:
                if isinstance(record, Chunk):
                    _check_chunk(path, record, limits.max_chunk_bytes)
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 - damaged bytes make the reader raise anything
        why = f"{type(exc).__name__}: {exc}"
        raise DatasetError(f"{path}: not a readable MCAP file ({why})") from None


def _check_chunk(path: Path, chunk, bound: int) -> None:
    size = chunk.uncompressed_size
    if chunk.compression not in _MCAP_COMPRESSIONS:
        raise DatasetError(f"{path}: MCAP chunk compression {chunk.compression!r} unknown")
    if size > bound:
        raise DatasetError(
            f"{path}: an MCAP chunk of {size / 2**20:.0f} MiB, more than {bound / 2**20:.0f} MiB"
        )
    data = _bounded_decompress(chunk.compression, chunk.data, size + 1)
    if len(data) != size:
        raise DatasetError(
            f"{path}: an MCAP chunk decompresses to {'more than ' if len(data) > size else ''}"
            f"{len(data)} bytes, its header says {size}"
        )


def _bounded_decompress(compression: str, data: bytes, limit: int) -> bytes:
    """At most ``limit`` bytes of ``data`` decompressed (all of them when shorter)."""
    if compression == "":
        return bytes(data[:limit])
    if compression == "lz4":
        import lz4.frame  # noqa: PLC0415 - an mcap dependency

        return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=limit)
    import zstandard  # noqa: PLC0415 - an mcap dependency

    stream = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=True)
    return stream.read(limit)


def _read_series(path: Path, reader, store, topic: str, types, limits: LogLimits) -> Series:
    """Decode every message of ``topic`` (which must be of one of ``types``)."""
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        known = sorted(f"{c.topic} ({c.msgtype})" for c in reader.connections)
        shown = ", ".join(known[:_SHOWN_TOPICS]) + (", ..." if len(known) > _SHOWN_TOPICS else "")
        raise DatasetError(f"{path}: no topic {topic!r}; the bag has {shown or 'no topic'}")
    wrong = sorted({c.msgtype for c in conns} - set(types))
    if wrong or len({c.msgtype for c in conns}) > 1:
        raise DatasetError(
            f"{path}: topic {topic} is {', '.join(sorted({c.msgtype for c in conns}))}, not "
            f"{' or '.join(types)}"
        )
    msgtype = conns[0].msgtype
    declared = sum(int(c.msgcount) for c in conns)
    if declared > limits.max_messages:
        raise DatasetError(
            f"{path}: topic {topic} has {declared} messages, more than {limits.max_messages}"
        )
    decode = _DECODERS[msgtype]
    header, log, values, frames = [], [], [], set()
    for _, stamp, raw in reader.messages(connections=conns):
        if len(log) >= limits.max_messages:
            raise DatasetError(
                f"{path}: topic {topic} has more than {limits.max_messages} messages"
            )
        if len(raw) > limits.max_message_bytes:
            raise DatasetError(
                f"{path}: a {msgtype} message of {len(raw)} bytes on {topic} at log time {stamp} "
                f"ns, more than {limits.max_message_bytes}"
            )
        try:
            msg = store.deserialize_cdr(raw, msgtype)
        except Exception as exc:  # noqa: BLE001 - garbage bytes raise anything
            raise DatasetError(
                f"{path}: message {len(log)} on {topic} does not decode as {msgtype} "
                f"({type(exc).__name__})"
            ) from None
        h, v, ids = decode(msg)
        header.append(h)
        log.append(int(stamp))
        values.append(v)
        if len(frames) < 16:
            frames.update(ids)
    width = 9 if msgtype == ODOMETRY else 3
    return Series(
        topic=topic,
        msgtype=msgtype,
        header_ns=None if msgtype == WRENCH else np.array(header, dtype=np.int64),
        log_ns=np.array(log, dtype=np.int64),
        values=np.array(values, dtype=np.float64).reshape(-1, width),
        frame_ids=tuple(sorted(frames)),
    )


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _decode_odometry(msg) -> tuple[int, list[float], tuple[str, ...]]:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    values = [p.x, p.y, q.x, q.y, q.z, q.w, lin.x, lin.y, ang.z]
    return _stamp_ns(msg.header), values, (msg.header.frame_id[:64], msg.child_frame_id[:64])


def _decode_wrench(msg) -> tuple[int, list[float], tuple[str, ...]]:
    return 0, [msg.force.x, msg.force.y, msg.torque.z], ()


def _decode_wrench_stamped(msg) -> tuple[int, list[float], tuple[str, ...]]:
    w = msg.wrench
    return _stamp_ns(msg.header), [w.force.x, w.force.y, w.torque.z], (msg.header.frame_id[:64],)


_DECODERS: dict[str, Callable] = {
    ODOMETRY: _decode_odometry,
    WRENCH: _decode_wrench,
    WRENCH_STAMPED: _decode_wrench_stamped,
}


# -------------------------------------------------------------------------------- writing
@dataclass(frozen=True)
class OdometryMessage:
    """One odometry message to write (log frame and axes; SI units)."""

    log_ns: int  # the bag's receive time
    stamp_ns: int  # header.stamp
    x: float
    y: float
    yaw: float
    u: float
    v: float
    r: float


@dataclass(frozen=True)
class WrenchMessage:
    """One commanded-wrench message to write (body axes of the log)."""

    log_ns: int
    stamp_ns: int  # header.stamp (unused for a plain Wrench)
    force_x: float
    force_y: float
    torque_z: float


@dataclass(frozen=True)
class LogTopics:
    """Topic names, types and frame ids of a log to write."""

    odometry: str = "/odom"
    wrench: str = "/cmd_wrench"
    wrench_type: str = WRENCH_STAMPED
    world_frame: str = "odom"
    body_frame: str = "base_link"
    # Standard deviations written into the odometry covariances (x, y, yaw; u, v, r).
    pose_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    twist_std: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.wrench_type not in WRENCH_TYPES:
            raise ConfigurationError(f"wrench type {self.wrench_type!r}; known: {WRENCH_TYPES}")


def write_log(
    path: str | Path,
    odometry: list[OdometryMessage],
    wrench: list[WrenchMessage],
    topics: LogTopics | None = None,
    storage: str = "mcap",
) -> None:
    """Write a rosbag2 directory at ``path`` (which must not exist) with the two topics.

    Messages go in receive-time order, as a recorder writes them.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

    if storage not in STORAGES:
        raise ConfigurationError(f"storage {storage!r} unknown; known: {', '.join(STORAGES)}")
    topics = topics or LogTopics()
    store = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    build = _Builder(store, topics)
    with Writer(Path(path), version=9, storage_plugin=plugin) as writer:
        odom_conn = writer.add_connection(topics.odometry, ODOMETRY, typestore=store)
        wrench_conn = writer.add_connection(topics.wrench, topics.wrench_type, typestore=store)
        for kind, msg in _merged(odometry, wrench):
            if kind == "odometry":
                writer.write(odom_conn, msg.log_ns, build.odometry(msg))
            else:
                writer.write(wrench_conn, msg.log_ns, build.wrench(msg))


def _merged(odometry, wrench) -> Iterator[tuple[str, object]]:
    items = [("odometry", m) for m in odometry] + [("wrench", m) for m in wrench]
    return iter(sorted(items, key=lambda item: item[1].log_ns))


class _Builder:
    """Serialised messages from the typestore's own classes."""

    def __init__(self, store, topics: LogTopics) -> None:
        self.store, self.topics = store, topics
        t = store.types
        self.Time, self.Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self.Point = t["geometry_msgs/msg/Point"]
        self.Quaternion = t["geometry_msgs/msg/Quaternion"]
        self.Vector3 = t["geometry_msgs/msg/Vector3"]
        self.Pose, self.Twist = t["geometry_msgs/msg/Pose"], t["geometry_msgs/msg/Twist"]
        self.PoseCov = t["geometry_msgs/msg/PoseWithCovariance"]
        self.TwistCov = t["geometry_msgs/msg/TwistWithCovariance"]
        self.Odometry, self.Wrench = t[ODOMETRY], t[WRENCH]
        self.WrenchStamped = t[WRENCH_STAMPED]
        self.pose_cov = _covariance(topics.pose_std, pose=True)
        self.twist_cov = _covariance(topics.twist_std, pose=False)

    def header(self, stamp_ns: int, frame: str):
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        return self.Header(stamp=self.Time(sec=sec, nanosec=nsec), frame_id=frame)

    def odometry(self, m: OdometryMessage) -> memoryview:
        from asv.logs.frames import yaw_quaternion  # noqa: PLC0415

        qx, qy, qz, qw = yaw_quaternion([m.yaw])[0]
        msg = self.Odometry(
            header=self.header(m.stamp_ns, self.topics.world_frame),
            child_frame_id=self.topics.body_frame,
            pose=self.PoseCov(
                pose=self.Pose(
                    position=self.Point(x=m.x, y=m.y, z=0.0),
                    orientation=self.Quaternion(x=qx, y=qy, z=qz, w=qw),
                ),
                covariance=self.pose_cov,
            ),
            twist=self.TwistCov(
                twist=self.Twist(
                    linear=self.Vector3(x=m.u, y=m.v, z=0.0),
                    angular=self.Vector3(x=0.0, y=0.0, z=m.r),
                ),
                covariance=self.twist_cov,
            ),
        )
        return self.store.serialize_cdr(msg, ODOMETRY)

    def wrench(self, m: WrenchMessage) -> memoryview:
        wrench = self.Wrench(
            force=self.Vector3(x=m.force_x, y=m.force_y, z=0.0),
            torque=self.Vector3(x=0.0, y=0.0, z=m.torque_z),
        )
        if self.topics.wrench_type == WRENCH:
            return self.store.serialize_cdr(wrench, WRENCH)
        header = self.header(m.stamp_ns, self.topics.body_frame)
        msg = self.WrenchStamped(header=header, wrench=wrench)
        return self.store.serialize_cdr(msg, WRENCH_STAMPED)


def _covariance(std: tuple[float, float, float], pose: bool) -> np.ndarray:
    """A 6x6 row-major covariance (x y z roll pitch yaw) with the planar variances set; the
    unobserved z, roll and pitch get a large variance, as REP 105 drivers write it."""
    cov = np.zeros(36)
    big = 1e6 if pose else 1e3
    for k, s in zip((0, 1, 5), std, strict=True):
        cov[7 * k] = float(s) ** 2
    for k in (2, 3, 4):
        cov[7 * k] = big
    return cov


def stamp_seconds(ns: np.ndarray, zero_ns: int) -> np.ndarray:
    """Integer nanosecond stamps as seconds after ``zero_ns`` (exact differences first)."""
    return (np.asarray(ns, dtype=np.int64) - np.int64(zero_ns)).astype(np.float64) * 1e-9
