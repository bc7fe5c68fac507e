"""The built-in MCAP recorder (``log.*`` parameters).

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
file holds the header and all complete chunks; the reader (:mod:`eye_orbit_core.bag`, re-exported
here for ROS-side callers) then reads them sequentially and reports that the file was truncated.

rclpy is imported only to CDR-serialize message objects (pre-serialized bytes need none).
"""

from __future__ import annotations

import functools
import json
import os
import signal
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml
from mcap.writer import CompressionType, Writer

from eye_orbit_core.bag import METADATA_NAME, BagContents, read_bag, write_rosbag2_metadata_yaml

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
_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE,
                "": CompressionType.NONE}

# mcap 1.3.0's Writer closes a chunk only when it outgrows chunk_size, and at finish(); it has no
# public call that closes the open chunk (the C++ writer has closeLastChunk(); a Python
# Writer.flush() is proposed upstream in foxglove/mcap pull request 1839, not released).
# Recorder.flush() needs one (on pause, and for messages at t = 0 in chunks of their own, which
# rosbags 0.10.9 would otherwise skip), so it calls the Writer's name-mangled private method.
# Looked up at import, so that an mcap without it fails here instead of silently not flushing.
_finalize_chunk = getattr(Writer, "_Writer__finalize_chunk", None)
if _finalize_chunk is None:
    raise ImportError("mcap's Writer has no _Writer__finalize_chunk, which Recorder.flush() needs to close "
                      "a chunk; install the pinned mcap==1.3.0")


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
        """The ``offered_qos_profiles`` string: a YAML list of one profile, in rosbag2's key
        order and without a final newline (as rosbag2's yaml-cpp emitter writes it). The
        durations are separate dicts: one shared object would be dumped as a YAML anchor."""
        profile = {"history": self.history, "depth": self.depth, "reliability": self.reliability,
                   "durability": self.durability, "deadline": dict(_INFINITE), "lifespan": dict(_INFINITE),
                   "liveliness": self.liveliness, "liveliness_lease_duration": dict(_INFINITE),
                   "avoid_ros_namespace_conventions": False}
        return yaml.safe_dump([profile], sort_keys=False).rstrip("\n")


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
                _finalize_chunk(self._writer)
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
