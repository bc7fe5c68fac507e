"""Full ROS 2 message definitions in the rosbag2 ``ros2msg`` form, without a ROS install.

rosbag2 (``rosbag2_cpp::LocalMessageDefinitionSource``) stores, for every topic type, the
type's ``.msg`` text followed by every type it depends on, recursively, each once::

    <text of pkg/msg/Type.msg>
    ================================================================================
    MSG: std_msgs/Header
    <text of std_msgs/msg/Header.msg>
    ...

Dependencies are found with the same regular expression rosbag2 uses (first token of each
line that is not a primitive type; a bare name is resolved in the current package) and are
visited in sorted order, depth first, so the text is byte-identical to what ``ros2 bag record``
writes for the same .msg files.

The .msg files are looked up in ``<prefix>/share/<pkg>/msg/`` where ``<prefix>`` is taken from
``AMENT_PREFIX_PATH``, from the install prefix of the package's Python module (this is how the
PyPI ``ros-jazzy-*`` wheels ship them: ``.venv/share/<pkg>/msg``) and from ``sys.prefix``. If a
.msg file cannot be found the definition is generated from the rosidl Python type support
(``get_fields_and_field_types()``): field types and names are exact, comments and constants are
lost (decoders do not need them).

Why not the rosbags typestore's ``generate_msgdef``: it regenerates the text from parsed fields,
so comments and the .msg layout are lost and dependencies come in visiting order, not sorted;
for none of the node's types is it byte-identical to what rosbag2 stores. Its RIHS01 hash is
identical to rclpy's for every one of them, so :func:`type_hash` uses it.
"""

from __future__ import annotations

import functools
import importlib
import os
import re
import sys
from pathlib import Path

__all__ = [
    "SEPARATOR",
    "normalize_type",
    "type_name_of",
    "message_class",
    "find_interface_file",
    "full_definition",
    "type_hash",
]

SEPARATOR = "=" * 80

# Same as rosbag2's MSG_FIELD_TYPE_REGEX (no MULTILINE: '^' is the start of the text only).
_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string".split()
)


def normalize_type(name: str) -> str:
    """'sensor_msgs/JointState' or 'sensor_msgs/msg/JointState' -> 'sensor_msgs/msg/JointState'."""
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3:
        return name.strip()
    raise ValueError(f"not a ROS 2 message type name: {name!r} (expected pkg/msg/Type)")


def type_name_of(msg_or_class) -> str:
    """ROS type name of an rclpy message instance or class, e.g. 'sensor_msgs/msg/JointState'."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    parts = cls.__module__.split(".")
    if len(parts) < 2 or not hasattr(cls, "get_fields_and_field_types"):
        raise TypeError(f"{cls!r} is not a generated ROS 2 message class")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"


def message_class(type_name: str):
    """The rclpy message class for a type name (imports ``pkg.msg``)."""
    pkg, ns, name = normalize_type(type_name).split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def _prefixes(pkg: str) -> list[Path]:
    out: list[Path] = []
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if p:
            out.append(Path(p))
    try:
        mod = importlib.import_module(pkg)
        # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py -> <prefix>
        out.append(Path(mod.__file__).resolve().parents[4])
    except Exception:  # noqa: BLE001 - package not importable: try the other prefixes
        pass
    out.append(Path(sys.prefix))
    return out


@functools.lru_cache(maxsize=None)
def find_interface_file(type_name: str, ext: str = ".msg") -> Path | None:
    pkg, ns, name = normalize_type(type_name).split("/")
    for prefix in _prefixes(pkg):
        f = prefix / "share" / pkg / ns / f"{name}{ext}"
        if f.is_file():
            return f
    return None


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for m in _FIELD_TYPE_RE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)  # std::set<std::string> order


# --- fallback: definition text from rosidl introspection -------------------------------------

_IDL_TO_MSG = {
    "double": "float64", "float": "float32", "boolean": "bool", "octet": "byte",
    "long double": "float64", "int8": "int8", "uint8": "uint8", "int16": "int16",
    "uint16": "uint16", "int32": "int32", "uint32": "uint32", "int64": "int64",
    "uint64": "uint64", "string": "string", "wstring": "wstring", "char": "char",
}


def _msg_field_type(idl: str) -> str:
    """'sequence<double, 3>' -> 'float64[<=3]', 'double[9]' -> 'float64[9]', ..."""
    m = re.fullmatch(r"sequence<(.+?)(?:,\s*(\d+))?>", idl)
    if m:
        return _msg_field_type(m.group(1)) + (f"[<={m.group(2)}]" if m.group(2) else "[]")
    m = re.fullmatch(r"(.+)\[(\d+)\]", idl)
    if m:
        return _msg_field_type(m.group(1)) + f"[{m.group(2)}]"
    m = re.fullmatch(r"(w?string)<(\d+)>", idl)
    if m:
        return f"{m.group(1)}<={m.group(2)}"
    return _IDL_TO_MSG.get(idl, idl)


def _introspected_text(type_name: str) -> str:
    cls = message_class(type_name)
    lines = [f"{_msg_field_type(t)} {n}" for n, t in cls.get_fields_and_field_types().items()]
    return "\n".join(lines) + "\n"


@functools.lru_cache(maxsize=None)
def _spec_text(type_name: str) -> tuple[str, str]:
    """(.msg text, source) for one type: source is the file path or 'introspection'."""
    f = find_interface_file(type_name, ".msg")
    if f is not None:
        return f.read_text(encoding="utf-8"), str(f)
    return _introspected_text(type_name), "introspection"


@functools.lru_cache(maxsize=None)
def full_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name``, as rosbag2 writes it."""
    root = normalize_type(type_name)
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise RuntimeError(f"recursion too deep resolving the definition of {root}")
        full = normalize_type(name)
        text, _ = _spec_text(full)
        out = text
        for dep in _dependencies(text, full.split("/")[0]):
            key = normalize_type(dep)
            if key in seen:
                continue
            seen.add(key)
            out += "\n" + SEPARATOR + "\n" + "MSG: " + dep + "\n" + append(dep, depth - 1)
        return out

    return append(root, 50)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """RIHS01 type hash of :func:`full_definition`'s definition, computed by the rosbags typestore.

    Registering the definition written into the bag (rather than taking rosbags' bundled Jazzy
    types) makes the hash describe exactly that schema; test_mcap_log checks that it equals the
    hash rclpy's graph introspection reports (what ``ros2 bag record`` stores) for every type
    the node records.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    full = normalize_type(type_name)
    store = get_typestore(Stores.EMPTY)  # a new store: builtin Time and Duration only
    store.register(get_types_from_msg(full_definition(full), full))
    return store.hash_rihs01(full)
