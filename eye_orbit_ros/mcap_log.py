"""The built-in MCAP recorder (``log.*`` parameters) and a bag reader that survives crashes.

Written files follow the rosbag2 MCAP storage conventions (``rosbag2_storage_mcap``, Jazzy):

* header profile ``ros2``; schemas with encoding ``ros2msg`` whose data is the full
  concatenated message definition (:mod:`eye_orbit_ros.msgdefs`); channels with message
  encoding ``cdr`` and metadata ``offered_qos_profiles`` (rosbag2 metadata version 9 YAML)
  and ``topic_type_hash`` (RIHS01);
* messages in compressed chunks (zstd by default, lz4 or none), each with message indexes,
  and the usual summary (schemas, channels, statistics, chunk and metadata indexes);
* log time = publish time = simulation time in ns;
* a Metadata record ``eye_orbit`` (:func:`eye_orbit_metadata`).

Every finished chunk is handed to the OS as soon as it is written, so after a hard kill the
file holds the header and all complete chunks; :func:`read_bag` then reads them sequentially
and reports that the file was truncated.

No ROS install is needed: rclpy (for CDR serialization of message objects) is only imported
when a message object, not pre-serialized bytes, is recorded.
"""

from __future__ import annotations

import functools
import io
import json
import os
import signal
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from . import msgdefs

__all__ = [
    "Recorder",
    "QosProfile",
    "BagContents",
    "read_bag",
    "eye_orbit_metadata",
    "write_rosbag2_metadata_yaml",
    "DEFAULT_CHUNK_SIZE",
    "METADATA_NAME",
]

DEFAULT_CHUNK_SIZE = 256 * 1024  # about 1 s of the node's default output: at most that is lost on kill
METADATA_NAME = "eye_orbit"
_INFINITE = (9223372036, 854775807)  # RMW_DURATION_INFINITE as {sec, nsec}
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE,
                "": CompressionType.NONE}


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("eye_orbit_ros")
    except Exception:  # noqa: BLE001
        return "unknown"


@dataclass(frozen=True)
class QosProfile:
    """An offered QoS profile, serialized like rosbag2 (metadata version 9)."""

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    liveliness: str = "automatic"

    def to_yaml(self) -> str:
        def dur(name: str) -> str:
            return f"  {name}:\n    sec: {_INFINITE[0]}\n    nsec: {_INFINITE[1]}\n"

        return (
            f"- history: {self.history}\n  depth: {self.depth}\n"
            f"  reliability: {self.reliability}\n  durability: {self.durability}\n"
            + dur("deadline") + dur("lifespan")
            + f"  liveliness: {self.liveliness}\n" + dur("liveliness_lease_duration")
            + "  avoid_ros_namespace_conventions: false"
        )


# what rclpy offers for the node's publishers: /clock uses rclpy's ClockQoS (best effort, depth 1)
_DEFAULT_QOS = {"/clock": QosProfile(depth=1, reliability="best_effort")}


@functools.lru_cache(maxsize=None)
def _normalize(type_name: str) -> str:
    return msgdefs.normalize_type(type_name)


@functools.lru_cache(maxsize=None)
def _type_of_class(cls) -> str:
    return msgdefs.type_name_of(cls)


class _FlushingFile:
    """Write-through file for mcap's Writer: each record batch (header, chunk, message indexes,
    summary) reaches the OS immediately, so a SIGKILL cannot lose a finished chunk."""

    def __init__(self, path: Path, fsync: bool):
        self._f = open(path, "wb", buffering=0)  # noqa: SIM115 - closed in close()
        self._fsync = fsync
        self.bytes_written = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            view = view[n:]
        self.bytes_written += len(data)
        if self._fsync:
            os.fsync(self._f.fileno())
        return len(data)

    def tell(self) -> int:
        return self.bytes_written

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if not self._f.closed:
            if self._fsync:
                os.fsync(self._f.fileno())
            self._f.close()


class Recorder:
    """MCAP bag writer following rosbag2's conventions.

    ``Recorder(path, compression="zstd"|"lz4"|"none", chunk_size=DEFAULT_CHUNK_SIZE)``. Topics
    are registered on their first :meth:`record` (or explicitly with :meth:`add_topic`). Thread
    safe; a context manager; :meth:`close` is idempotent and also runs at interpreter exit.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        compression: str = "zstd",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        *,
        library: str | None = None,
        qos: Mapping[str, QosProfile] | None = None,
        fsync: bool = False,
    ):
        comp = (compression or "none").lower()
        if comp not in _COMPRESSION:
            raise ValueError(f"log.compression must be one of zstd, lz4, none (got {compression!r})")
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive (got {chunk_size})")
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            self.path = self.path.with_name(self.path.name + ".mcap")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.compression = "none" if comp == "" else comp
        self.chunk_size = int(chunk_size)
        self._qos = dict(_DEFAULT_QOS)
        self._qos.update(qos or {})
        self._lock = threading.Lock()
        self._owner: int | None = None  # thread id holding the lock (for signal handlers)
        self._pending_signal: int | None = None
        self._closed_by_signal = 0  # the signal that closed the bag, if one did
        self._prev_handlers: dict[int, Any] = {}
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, type)
        self._sequence: dict[int, int] = {}
        self._serialize = None
        self.message_count = 0
        self._closed = False
        self._file = _FlushingFile(self.path, fsync)
        self._writer = Writer(
            self._file,
            chunk_size=self.chunk_size,
            compression=_COMPRESSION[comp],
            enable_crcs=True,
        )
        self._writer.start(
            profile="ros2",
            library=library or f"eye_orbit_ros {_package_version()} (mcap-python)",
        )
        import atexit
        import weakref

        ref = weakref.ref(self)
        atexit.register(lambda: (r := ref()) is not None and r.close())

    # --- writing -------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def bytes_written(self) -> int:
        return self._file.bytes_written

    def _acquire(self):
        self._lock.acquire()
        self._owner = threading.get_ident()

    def _release(self):
        self._owner = None
        self._lock.release()
        sig = self._pending_signal
        if sig is not None and threading.current_thread() is threading.main_thread():
            self._pending_signal = None
            self.close()
            self._closed_by_signal = sig
            self._chain_signal(sig)

    def _add_topic_locked(self, topic: str, type_name: str, qos: QosProfile | None) -> int:
        type_name = msgdefs.normalize_type(type_name)
        if topic in self._channels:
            cid, known = self._channels[topic]
            if known != type_name:
                raise ValueError(f"topic {topic!r} is recorded as {known}, not {type_name}")
            return cid
        sid = self._schemas.get(type_name)
        if sid is None:
            sid = self._writer.register_schema(
                name=type_name,
                encoding="ros2msg",
                data=msgdefs.full_definition(type_name).encode("utf-8"),
            )
            self._schemas[type_name] = sid
        qos = qos or self._qos.get(topic) or QosProfile()
        cid = self._writer.register_channel(
            topic=topic,
            message_encoding="cdr",
            schema_id=sid,
            metadata={
                "offered_qos_profiles": qos.to_yaml(),
                "topic_type_hash": msgdefs.type_hash(type_name),
            },
        )
        self._channels[topic] = (cid, type_name)
        self._sequence[cid] = 0
        return cid

    def add_topic(self, topic: str, type_name: str, qos: QosProfile | None = None) -> int:
        """Register ``topic`` with its type (``pkg/msg/Type``) and offered QoS; returns its id."""
        self._acquire()
        try:
            self._check_open()
            return self._add_topic_locked(topic, type_name, qos)
        finally:
            self._release()

    def record(
        self,
        topic: str,
        msg: Any,
        log_time_ns: int,
        type_name: str | None = None,
        publish_time_ns: int | None = None,
    ) -> None:
        """Record one message at ``log_time_ns`` (simulation time, ns).

        ``msg`` is an rclpy message object (serialized to CDR here) or already serialized CDR
        bytes, in which case ``type_name`` is required unless the topic is already registered.
        """
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
            if type_name is None:
                known = self._channels.get(topic)
                if known is None:
                    raise ValueError(f"type_name is needed for the first raw message on {topic!r}")
                type_name = known[1]
            else:
                type_name = _normalize(type_name)
        else:
            if self._serialize is None:
                from rclpy.serialization import serialize_message

                self._serialize = serialize_message
            type_name = _type_of_class(type(msg))  # the object's own type, always
            data = self._serialize(msg)
        t = int(log_time_ns)
        if t < 0:
            raise ValueError(f"log time must be >= 0 ns (got {t})")
        self._acquire()
        try:
            self._check_open()
            entry = self._channels.get(topic)
            cid = entry[0] if entry and entry[1] == type_name else self._add_topic_locked(topic, type_name, None)
            seq = self._sequence[cid] + 1
            self._sequence[cid] = seq
            self._writer.add_message(
                channel_id=cid,
                log_time=t,
                data=data,
                publish_time=t if publish_time_ns is None else int(publish_time_ns),
                sequence=seq,
            )
            self.message_count += 1
        finally:
            self._release()

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Write an MCAP Metadata record. Non-string values are JSON-encoded."""
        clean = {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True) for k, v in data.items()}
        self._acquire()
        try:
            self._check_open()
            self._writer.add_metadata(name, clean)
        finally:
            self._release()

    def flush(self) -> None:
        """Close the current chunk now (e.g. on pause), so that it survives a hard kill."""
        self._acquire()
        try:
            if not self._closed:
                finalize = getattr(self._writer, "_Writer__finalize_chunk", None)
                if finalize is not None:
                    finalize()
        finally:
            self._release()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer. Safe to call more than once."""
        if self._closed:
            return
        if self._owner == threading.get_ident():
            # called from a signal handler that interrupted record() on this thread
            self._pending_signal = self._pending_signal or 0
            return
        with self._lock:
            self._close_locked()

    def _close_locked(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()
            self.restore_signal_handlers()

    def _check_open(self) -> None:
        if self._closed:
            if self._closed_by_signal:
                # the signal closed the bag, but what its previous handler raised was lost: a
                # signal that lands while Python runs a finalizer (__del__, a weakref callback)
                # has its exception printed and dropped there. Deliver it again, here, once.
                sig, self._closed_by_signal = self._closed_by_signal, 0
                self._chain_signal(sig)
            raise RuntimeError(f"recorder for {self.path} is closed")

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- signals -------------------------------------------------------------------------

    def install_signal_handlers(self, signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM)) -> None:
        """Close the bag on SIGINT/SIGTERM, then hand the signal to the previous handler.

        Must be called from the main thread. If the signal arrives while this thread is inside
        :meth:`record`, closing waits until that message is written. The node should still
        close the recorder in a ``finally`` (rclpy turns SIGINT into a context shutdown).
        A signal the process ignores is left ignored: a shell starts background jobs with
        SIGINT ignored, and such a job must not lose its recording to a Ctrl-C meant for others.
        """
        for sig in signals:
            if signal.getsignal(sig) == signal.SIG_IGN:
                continue
            self._prev_handlers[sig] = signal.signal(sig, self._on_signal)

    def restore_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig, prev in list(self._prev_handlers.items()):
            if signal.getsignal(sig) == self._on_signal:
                signal.signal(sig, prev if prev is not None else signal.SIG_DFL)
        # keep the map: _chain_signal needs it after close

    def _on_signal(self, signum, frame) -> None:
        # Signal handlers run on the main thread between bytecodes. If the main thread is inside
        # record() it holds the (non-reentrant) lock and cannot release it while this handler
        # runs: then defer, and _release() closes the bag once the message is written. Another
        # thread holding the lock releases it within microseconds.
        if self._closed:
            self._chain_signal(signum)
            return
        if not self._lock.acquire(timeout=0.5):
            self._pending_signal = signum
            return
        try:
            self._close_locked()
        finally:
            self._lock.release()
        self._closed_by_signal = signum
        self._chain_signal(signum)

    def _chain_signal(self, signum: int) -> None:
        if not signum:
            return
        prev = self._prev_handlers.get(signum, signal.SIG_DFL)
        if callable(prev):
            prev(signum, None)
        elif prev == signal.SIG_IGN:
            return
        else:  # SIG_DFL: re-deliver with the default action (terminate)
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)


# --- metadata --------------------------------------------------------------------------


def eye_orbit_metadata(
    *,
    model: str,
    parameter_set: str,
    model_hash: str,
    dt: float,
    parameters: Mapping[str, Any],
    version: str | None = None,
    **extra: Any,
) -> dict[str, str]:
    """The ``eye_orbit`` metadata record: every value a string (nested values JSON)."""
    out = {
        "model": str(model),
        "parameter_set": str(parameter_set),
        "model_hash": str(model_hash),
        "version": version or _package_version(),
        "dt": repr(float(dt)),
        "parameters": json.dumps(dict(parameters), sort_keys=True, default=_json_default),
    }
    for k, v in extra.items():
        out[k] = v if isinstance(v, str) else json.dumps(v, sort_keys=True, default=_json_default)
    return out


def _json_default(obj):
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return str(obj)


# --- reading ---------------------------------------------------------------------------


@dataclass
class BagContents:
    path: Path
    topics: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)  # topic -> pkg/msg/Type
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)  # type -> definition text
    profile: str = ""
    library: str = ""
    truncated: bool = False
    message: str = ""
    chunks: int = 0

    @property
    def message_count(self) -> int:
        return sum(len(v) for v in self.topics.values())

    def eye_orbit(self) -> dict[str, Any]:
        """The ``eye_orbit`` metadata record with JSON values decoded."""
        out: dict[str, Any] = {}
        for k, v in self.metadata.get(METADATA_NAME, {}).items():
            try:
                out[k] = json.loads(v) if k != "version" and k != "model_hash" else v
            except ValueError:
                out[k] = v
        return out


def _decoder_factory():
    from mcap_ros2.decoder import DecoderFactory

    return DecoderFactory()


def _has_footer(f) -> bool:
    try:
        size = f.seek(0, io.SEEK_END)
        if size < 8 + 9 + 20 + 8:
            return False
        f.seek(-(20 + 9 + 8), io.SEEK_END)
        rec = next(StreamReader(f, skip_magic=True).records)
        return isinstance(rec, Footer)
    except (McapError, StopIteration, ValueError, OSError, EOFError, Exception):  # noqa: BLE001
        return False
    finally:
        f.seek(0)


def read_bag(path: str | os.PathLike, decode: bool = True, topics: Iterable[str] | None = None) -> BagContents:
    """Read every message of an MCAP bag (log-time order for complete files).

    ``decode=True`` gives messages decoded by mcap-ros2-support; ``False`` gives the raw CDR
    bytes. For a file without footer (the recorder was killed) the data section is read
    sequentially: every complete chunk is returned, ``truncated`` is True and ``message`` says
    what was read.
    """
    path = Path(path)
    want = set(topics) if topics is not None else None
    out = BagContents(path=path)
    with open(path, "rb") as f:
        if _has_footer(f):
            reader = make_reader(f, decoder_factories=[_decoder_factory()] if decode else ())
            header = reader.get_header()
            out.profile, out.library = header.profile, header.library
            summary = reader.get_summary()
            if summary is not None:
                out.chunks = len(summary.chunk_indexes)
                for ch in summary.channels.values():
                    sc = summary.schemas.get(ch.schema_id)
                    if sc is not None:
                        out.types[ch.topic] = sc.name
                        out.schemas[sc.name] = sc.data.decode("utf-8")
                    out.topics.setdefault(ch.topic, [])
            it = reader.iter_decoded_messages(topics=want, log_time_order=True) if decode else (
                (s, c, m, m.data) for s, c, m in reader.iter_messages(topics=want, log_time_order=True))
            for schema, channel, message, obj in it:
                out.topics.setdefault(channel.topic, []).append((message.log_time, obj))
                if schema is not None:
                    out.types.setdefault(channel.topic, schema.name)
            for md in reader.iter_metadata():
                out.metadata[md.name] = dict(md.metadata)
            if want is not None:
                out.topics = {k: v for k, v in out.topics.items() if k in want}
            out.message = f"{path.name}: complete; {out.message_count} messages on {len(out.topics)} topics"
            return out
        return _read_truncated(f, path, out, decode, want)


def _read_truncated(f, path: Path, out: BagContents, decode: bool, want) -> BagContents:
    out.truncated = True
    factory = _decoder_factory() if decode else None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    error = ""
    ended_cleanly = False

    def on_record(rec) -> None:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
            out.schemas[rec.name] = rec.data.decode("utf-8", "replace")
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
            sc = schemas.get(rec.schema_id)
            if sc is not None:
                out.types[rec.topic] = sc.name
            if want is None or rec.topic in want:
                out.topics.setdefault(rec.topic, [])
        elif isinstance(rec, Message):
            ch = channels.get(rec.channel_id)
            if ch is None or (want is not None and ch.topic not in want):
                return
            obj: Any = rec.data
            if factory is not None:
                dec = decoders.get(ch.id)
                if dec is None:
                    dec = factory.decoder_for(ch.message_encoding, schemas.get(ch.schema_id))
                    decoders[ch.id] = dec
                obj = dec(rec.data) if dec is not None else rec.data
            out.topics.setdefault(ch.topic, []).append((rec.log_time, obj))
        elif isinstance(rec, Metadata):
            out.metadata[rec.name] = dict(rec.metadata)

    reader = StreamReader(f, skip_magic=False, emit_chunks=True)
    try:
        for rec in reader.records:
            if isinstance(rec, Chunk):
                inner = breakup_chunk(rec, validate_crc=True)  # whole chunk or nothing
                out.chunks += 1
                for r in inner:
                    on_record(r)
            elif isinstance(rec, Footer):
                ended_cleanly = True
                break
            else:
                from mcap.records import Header as _Header

                if isinstance(rec, _Header):
                    out.profile, out.library = rec.profile, rec.library
                on_record(rec)
    except Exception as exc:  # noqa: BLE001 - the cut can fall anywhere
        if isinstance(exc, (EOFError, struct.error)) or type(exc).__name__ == "EndOfFile":
            error = "the last record is incomplete"
        else:
            error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    for lst in out.topics.values():
        lst.sort(key=lambda x: x[0])
    n = out.message_count
    if ended_cleanly:
        out.message = f"{path.name}: footer without trailing magic; read {n} messages from {out.chunks} chunks"
    else:
        out.message = (
            f"{path.name}: file is truncated (no summary/footer; the recorder did not finish, "
            f"e.g. it was killed); read {n} messages from {out.chunks} complete chunks"
            + (f"; stopped where {error}" if error else "")
        )
    return out


# --- rosbag2 directory metadata (for rosbags and older ros2 bag tools) -----------------------


def write_rosbag2_metadata_yaml(mcap_path: str | os.PathLike, bag_dir: str | os.PathLike | None = None) -> Path:
    """Write a rosbag2 ``metadata.yaml`` (version 9) describing a complete .mcap file.

    The .mcap must be in ``bag_dir`` (default: its own directory). ``ros2 bag`` on Jazzy reads a
    bare .mcap file without it; readers that only accept bag directories (``rosbags``) need it.
    """
    mcap_path = Path(mcap_path)
    bag_dir = Path(bag_dir) if bag_dir is not None else mcap_path.parent
    with open(mcap_path, "rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        raise ValueError(f"{mcap_path}: no summary/statistics (truncated?)")
    st = summary.statistics
    lines = [
        "rosbag2_bagfile_information:",
        "  version: 9",
        "  storage_identifier: mcap",
        "  duration:",
        f"    nanoseconds: {st.message_end_time - st.message_start_time if st.message_count else 0}",
        "  starting_time:",
        f"    nanoseconds_since_epoch: {st.message_start_time if st.message_count else 0}",
        f"  message_count: {st.message_count}",
        "  topics_with_message_count:",
    ]
    for cid, ch in summary.channels.items():
        sc = summary.schemas[ch.schema_id]
        qos = ch.metadata.get("offered_qos_profiles", "")
        lines += [
            "    - topic_metadata:",
            f"        name: {json.dumps(ch.topic)}",
            f"        type: {sc.name}",
            f"        serialization_format: {ch.message_encoding}",
            f"        offered_qos_profiles: {json.dumps(qos)}",
            f"        type_description_hash: {json.dumps(ch.metadata.get('topic_type_hash', ''))}",
            f"      message_count: {st.channel_message_counts.get(cid, 0)}",
        ]
    lines += [
        "  compression_format: \"\"",
        "  compression_mode: \"\"",
        "  relative_file_paths:",
        f"    - {json.dumps(mcap_path.name)}",
        "  files:",
        f"    - path: {json.dumps(mcap_path.name)}",
        "      starting_time:",
        f"        nanoseconds_since_epoch: {st.message_start_time if st.message_count else 0}",
        "      duration:",
        f"        nanoseconds: {st.message_end_time - st.message_start_time if st.message_count else 0}",
        f"      message_count: {st.message_count}",
        "  custom_data: ~",
        "  ros_distro: jazzy",
    ]
    out = bag_dir / "metadata.yaml"
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out
