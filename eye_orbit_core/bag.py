"""Reading MCAP bags without ROS: complete files, and files a killed recorder left behind.

A complete file (summary and footer) is read through its index with mcap's reader. A file
without footer is read record by record in the order it was written (:func:`file_records`):
every chunk is CRC-checked and taken whole or not at all, so what is returned is exactly the
finished chunks, and :class:`BagContents` says the file was truncated. Messages are decoded by
mcap-ros2-support from the definitions stored in the file, so no ROS install is needed.

:func:`write_rosbag2_metadata_yaml` gives a complete file the ``metadata.yaml`` that readers
which only open rosbag2 directories (rosbags) need.
"""
from __future__ import annotations

import io
import json
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory

__all__ = ["BagError", "BagContents", "METADATA_NAME", "MCAP_MAGIC", "resolve", "open_bag", "read_bag",
           "file_records", "Decoders", "write_rosbag2_metadata_yaml"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
METADATA_NAME = "eye_orbit"  # the metadata record the node's recorder writes first


class BagError(Exception):
    """A bag the offline tools cannot use; the message names the file and the problem."""


@dataclass
class BagContents:
    path: Path
    topics: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)  # topic -> [(log time ns, msg)]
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
        """The ``eye_orbit`` metadata record with its JSON values decoded (version, model hash and
        ROM SHA-256 stay strings)."""
        out: dict[str, Any] = {}
        for k, v in self.metadata.get(METADATA_NAME, {}).items():
            try:
                out[k] = json.loads(v) if k not in ("version", "model_hash", "rom_sha256") else v
            except ValueError:
                out[k] = v
        return out


def resolve(path) -> Path:
    """A .mcap file, or a rosbag2 directory holding exactly one; BagError if it is not an MCAP file."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
        if len(files) != 1:
            raise BagError(f"{p}: a directory must hold exactly one .mcap file, found {len(files)}")
        p = files[0]
    if not p.exists():
        raise BagError(f"{p}: no such file")
    if not p.is_file():
        raise BagError(f"{p}: not a regular file")
    try:
        with open(p, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as e:
        raise BagError(f"{p}: cannot read ({e.strerror})") from None
    if head != MCAP_MAGIC:
        raise BagError(f"{p}: not an MCAP file (no MCAP magic at the start; "
                       f"{'empty file' if not head else 'first bytes ' + head.hex()})")
    return p


def open_bag(path) -> tuple[Path, BagContents]:
    """:func:`read_bag` of :func:`resolve`\\ (path), with every failure as a BagError naming the file."""
    p = resolve(path)
    try:
        return p, read_bag(p)
    except Exception as e:  # noqa: BLE001 - mcap raises many types; name it
        raise BagError(f"{p}: cannot read the MCAP file ({type(e).__name__}: {e})") from None


class Decoders:
    """mcap-ros2-support decoders per channel, from the Schema and Channel records seen so far."""

    def __init__(self):
        self._factory = DecoderFactory()
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self._decoders: dict[int, Any] = {}

    def note(self, rec) -> None:
        """Remember a Schema or Channel record (other records are ignored)."""
        if isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec

    def decode(self, message: Message):
        ch = self.channels[message.channel_id]
        dec = self._decoders.get(ch.id)
        if dec is None:
            dec = self._decoders[ch.id] = self._factory.decoder_for(ch.message_encoding, self.schemas.get(ch.schema_id))
        return dec(message.data) if dec is not None else message.data


def file_records(f) -> Iterator[Any]:
    """The records of an open MCAP file in the order they were written, up to and including the
    DataEnd or Footer record. Each Chunk record is followed by the records it holds, after its
    CRC was checked: a chunk is taken whole or not at all. On a truncated file this raises where
    the cut is, after every complete record."""
    for rec in StreamReader(f, skip_magic=False, emit_chunks=True).records:
        if isinstance(rec, Chunk):
            inner = breakup_chunk(rec, validate_crc=True)
            yield rec
            yield from inner
        else:
            yield rec
            if isinstance(rec, (DataEnd, Footer)):
                return


def _has_footer(f) -> bool:
    try:
        size = f.seek(0, io.SEEK_END)
        if size < 8 + 9 + 20 + 8:
            return False
        f.seek(-(20 + 9 + 8), io.SEEK_END)
        rec = next(StreamReader(f, skip_magic=True).records)
        return isinstance(rec, Footer)
    except Exception:  # noqa: BLE001 - whatever the tail holds, it is not a footer
        return False
    finally:
        f.seek(0)


def read_bag(path: str | os.PathLike, decode: bool = True, topics: Iterable[str] | None = None) -> BagContents:
    """Every message of an MCAP bag, per topic in log-time order.

    ``decode=True`` gives messages decoded by mcap-ros2-support; ``False`` the raw CDR bytes.
    A file without footer (the recorder was killed) gives every complete chunk, ``truncated``
    True and a ``message`` that says what was read.
    """
    path = Path(path)
    want = set(topics) if topics is not None else None
    out = BagContents(path=path)
    with open(path, "rb") as f:
        if not _has_footer(f):
            return _read_truncated(f, path, out, decode, want)
        reader = make_reader(f, decoder_factories=[DecoderFactory()] if decode else ())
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


def _read_truncated(f, path: Path, out: BagContents, decode: bool, want) -> BagContents:
    out.truncated = True
    decoders = Decoders()
    error = ""
    data_end = False
    try:
        for rec in file_records(f):
            decoders.note(rec)
            if isinstance(rec, Header):
                out.profile, out.library = rec.profile, rec.library
            elif isinstance(rec, Schema):
                out.schemas[rec.name] = rec.data.decode("utf-8", "replace")
            elif isinstance(rec, Channel):
                sc = decoders.schemas.get(rec.schema_id)
                if sc is not None:
                    out.types[rec.topic] = sc.name
                if want is None or rec.topic in want:
                    out.topics.setdefault(rec.topic, [])
            elif isinstance(rec, Message):
                ch = decoders.channels.get(rec.channel_id)
                if ch is not None and (want is None or ch.topic in want):
                    out.topics.setdefault(ch.topic, []).append(
                        (rec.log_time, decoders.decode(rec) if decode else rec.data))
            elif isinstance(rec, Metadata):
                out.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Chunk):
                out.chunks += 1
            elif isinstance(rec, (DataEnd, Footer)):
                data_end = True
    except Exception as exc:  # noqa: BLE001 - the cut can fall anywhere
        if isinstance(exc, (EOFError, struct.error)) or type(exc).__name__ == "EndOfFile":
            error = "the last record is incomplete"
        else:
            error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    for lst in out.topics.values():
        lst.sort(key=lambda x: x[0])
    n = out.message_count
    if data_end:
        out.message = (f"{path.name}: the data section is complete but the summary or footer is damaged; "
                       f"read {n} messages from {out.chunks} chunks")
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
        raise BagError(f"{mcap_path}: no summary/statistics (truncated?); run eye-orbit's reader on it instead")
    st = summary.statistics
    start = st.message_start_time if st.message_count else 0
    duration = st.message_end_time - st.message_start_time if st.message_count else 0
    topics = []
    for cid, ch in summary.channels.items():
        topics.append({
            "topic_metadata": {
                "name": ch.topic,
                "type": summary.schemas[ch.schema_id].name,
                "serialization_format": ch.message_encoding,
                "offered_qos_profiles": ch.metadata.get("offered_qos_profiles", ""),
                "type_description_hash": ch.metadata.get("topic_type_hash", ""),
            },
            "message_count": st.channel_message_counts.get(cid, 0),
        })
    info = {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": st.message_count,
        "topics_with_message_count": topics,
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [mcap_path.name],
        "files": [{"path": mcap_path.name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": st.message_count}],
        "custom_data": None,
        "ros_distro": "jazzy",
    }
    out = bag_dir / "metadata.yaml"
    out.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False), encoding="utf-8")
    return out
