"""Column extraction from CDR-encoded ROS 2 messages, driven by the bag's own schema.

Two extractors with one interface, ``extract(data: bytes) -> tuple`` of the requested leaf
fields in request order:

- :func:`compile_fast_extractor`: reads the requested leaves with precompiled ``struct``
  layouts, without building message objects. It supports messages whose fields are
  primitives, strings, primitive arrays and nested messages (not arrays of messages), i.e.
  every message of the flutter loop. It is checked field by field against mcap_ros2's
  decoder in ``tests/test_bag_cdr.py``.
- :func:`compile_decoder_extractor`: decodes with ``mcap_ros2.decoder.DecoderFactory`` and
  picks the leaves by attribute; used for every schema the fast path does not support.

Leaf values are Python ``int``, ``float``, ``bool``, ``str``, or a tuple of numbers for a
primitive array (strings arrays as a tuple of ``str``).
"""
import struct
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from mcap.records import Schema
from mcap_ros2._dynamic import _for_each_msgdef  # the splitter mcap_ros2's decoder itself uses
from mcap_ros2.decoder import DecoderFactory

# ROS 2 primitive -> (struct code, size in bytes); alignment equals size in XCDR1.
PRIMITIVES = {
    "bool": ("?", 1), "byte": ("B", 1), "char": ("b", 1), "int8": ("b", 1), "uint8": ("B", 1),
    "int16": ("h", 2), "uint16": ("H", 2), "int32": ("i", 4), "uint32": ("I", 4),
    "int64": ("q", 8), "uint64": ("Q", 8), "float32": ("f", 4), "float64": ("d", 8),
}
# mcap_ros2 adds these when a schema text omits them; builtin_interfaces defines sec as int32.
_BUILTIN_TIME_FIELDS = (("sec", "int32"), ("nanosec", "uint32"))
_BUILTIN_DEFAULTS = ("builtin_interfaces/Time", "builtin_interfaces/Duration")


@dataclass(frozen=True)
class Leaf:
    """One leaf field of a message, nested messages flattened with dots.

    Attributes
    ----------
    path : str
        Dotted field path, e.g. ``"header.stamp.sec"``.
    kind : str
        ``"primitive"``, ``"string"``, ``"array"`` (primitive or string elements) or
        ``"unsupported"`` (arrays of messages, wstring).
    type_name : str
        ROS 2 element type name (``"float64"``, ``"string"``, ...).
    array_size : int or None
        Length of a fixed-size array, None for a dynamic one or a non-array.
    """

    path: str
    kind: str
    type_name: str
    array_size: Optional[int] = None


def _message_definitions(schema_name: str, schema_text: str) -> Dict[str, list]:
    """Map ``pkg/Type`` -> list of (field name, rosidl Type) for every definition in a schema."""
    definitions: Dict[str, list] = {
        name: [(field_name, type_name) for field_name, type_name in _BUILTIN_TIME_FIELDS]
        for name in _BUILTIN_DEFAULTS
    }

    def collect(_full_name, short_name, msgdef):
        definitions[short_name] = [(field.name, field.type) for field in msgdef.fields]

    _for_each_msgdef(schema_name, schema_text, collect)
    return definitions


def _short_name(schema_name: str) -> str:
    parts = schema_name.split("/")
    return f"{parts[0]}/{parts[-1]}"


def message_leaves(schema_name: str, schema_text: str) -> List[Leaf]:
    """Leaf fields of a message type in serialization order.

    Parameters
    ----------
    schema_name : str
        ``pkg/msg/Type`` as stored in the bag's Schema record.
    schema_text : str
        The ``ros2msg`` schema text with its dependencies.

    Returns
    -------
    list of Leaf
    """
    definitions = _message_definitions(schema_name, schema_text)
    leaves: List[Leaf] = []

    def walk(type_key: str, prefix: str):
        if type_key not in definitions:
            raise ValueError(f"schema {schema_name} has no definition of {type_key}")
        fields = definitions[type_key]
        for name, ros_type in fields:
            path = prefix + name
            if isinstance(ros_type, str):  # builtin default: primitive type name
                leaves.append(Leaf(path, "primitive", ros_type))
                continue
            base = ros_type.type if ros_type.is_primitive_type() else f"{ros_type.pkg_name}/{ros_type.type}"
            size = ros_type.array_size if ros_type.is_fixed_size_array() else None
            if not ros_type.is_primitive_type():
                if ros_type.is_array:
                    leaves.append(Leaf(path, "unsupported", base, size))
                else:
                    walk(base, path + ".")
            elif base == "wstring":
                leaves.append(Leaf(path, "unsupported", base, size))
            elif ros_type.is_array:
                leaves.append(Leaf(path, "array", base, size))
            elif base == "string":
                leaves.append(Leaf(path, "string", base))
            else:
                leaves.append(Leaf(path, "primitive", base))

    walk(_short_name(schema_name), "")
    return leaves


def _check_requested(leaves: Sequence[Leaf], fields: Sequence[str], schema_name: str):
    known = {leaf.path for leaf in leaves}
    for field in fields:
        if field not in known:
            raise KeyError(f"{schema_name} has no leaf field {field!r}")


def compile_fast_extractor(schema_name: str, schema_text: str, fields: Sequence[str],
                           other_encoding: Optional[Callable[[bytes], tuple]] = None
                           ) -> Optional[Callable[[bytes], tuple]]:
    """Extractor of the leaves ``fields`` reading little-endian CDR with ``struct``.

    Parameters
    ----------
    schema_name, schema_text : str
        The bag's Schema record (name and decoded ``ros2msg`` text).
    fields : sequence of str
        Dotted leaf paths to extract, in the order of the returned tuple.
    other_encoding : callable, optional
        Extractor for payloads that are not plain little-endian CDR (e.g. big-endian), such
        as :func:`compile_decoder_extractor`'s; without it those raise ``ValueError``.

    Returns
    -------
    callable or None
        ``extract(data) -> tuple``; None when the schema has a field this path does not
        support (the caller then uses :func:`compile_decoder_extractor`).

    Raises
    ------
    KeyError
        A requested field is not a leaf of the message.
    """
    leaves = message_leaves(schema_name, schema_text)
    _check_requested(leaves, fields, schema_name)
    if any(leaf.kind == "unsupported" for leaf in leaves):
        return None
    slot_of = {path: index for index, path in enumerate(fields)}
    # Program: consecutive primitives form one segment read by one struct per start alignment.
    program: List[tuple] = []
    for leaf in leaves:
        slot = slot_of.get(leaf.path)
        if leaf.kind == "primitive":
            if program and program[-1][0] == "segment":
                program[-1][1].append((leaf.type_name, slot))
            else:
                program.append(("segment", [(leaf.type_name, slot)]))
        elif leaf.kind == "string":
            program.append(("string", slot))
        else:
            program.append(("array", leaf.type_name, leaf.array_size, slot))
    # Nothing after the last requested leaf needs reading.
    wanted_steps = [index for index, step in enumerate(program)
                    if (step[0] == "segment" and any(slot is not None for _, slot in step[1]))
                    or (step[0] != "segment" and step[-1] is not None)]
    del program[(wanted_steps[-1] + 1 if wanted_steps else 0):]
    n_fields = len(fields)
    segment_cache: Dict[Tuple[int, int], Tuple[struct.Struct, List[int], int]] = {}

    def segment_layout(index: int, members: list, residue: int):
        # Padding depends on the start offset modulo 8 (the largest alignment).
        offset = residue
        codes = ["<"]
        slots = []
        for type_name, slot in members:
            code, size = PRIMITIVES[type_name]
            pad = -offset % size
            if pad:
                codes.append(f"{pad}x")
            codes.append(code if slot is not None else f"{size}x")
            if slot is not None:
                slots.append(slot)
            offset += pad + size
        layout = (struct.Struct("".join(codes)), slots, offset - residue)
        segment_cache[(index, residue)] = layout
        return layout

    unpack_uint32 = struct.Struct("<I").unpack_from

    def extract(data: bytes) -> tuple:
        if data[1] != 1:
            if other_encoding is None:
                raise ValueError("CDR payload is not plain little-endian CDR")
            return other_encoding(data)
        out = [None] * n_fields
        offset = 0  # relative to the end of the 4-byte encapsulation header
        for index, step in enumerate(program):
            kind = step[0]
            if kind == "segment":
                layout = segment_cache.get((index, offset & 7))
                if layout is None:
                    layout = segment_layout(index, step[1], offset & 7)
                unpacker, slots, length = layout
                for slot, value in zip(slots, unpacker.unpack_from(data, 4 + offset)):
                    out[slot] = value
                offset += length
            elif kind == "string":
                offset += -offset % 4
                (length,) = unpack_uint32(data, 4 + offset)
                offset += 4
                if step[1] is not None:
                    out[step[1]] = data[4 + offset:4 + offset + max(length - 1, 0)].decode()
                offset += length
            else:
                _, type_name, fixed_size, slot = step
                if fixed_size is None:
                    offset += -offset % 4
                    (count,) = unpack_uint32(data, 4 + offset)
                    offset += 4
                else:
                    count = fixed_size
                if type_name == "string":
                    values = []
                    for _ in range(count):
                        offset += -offset % 4
                        (length,) = unpack_uint32(data, 4 + offset)
                        offset += 4
                        values.append(data[4 + offset:4 + offset + max(length - 1, 0)].decode())
                        offset += length
                    if slot is not None:
                        out[slot] = tuple(values)
                    continue
                code, size = PRIMITIVES[type_name]
                if count:
                    offset += -offset % size
                if slot is not None:
                    out[slot] = struct.unpack_from(f"<{count}{code}", data, 4 + offset)
                offset += count * size
        return tuple(out)

    return extract


def compile_decoder_extractor(schema: Schema, fields: Sequence[str],
                              factory: DecoderFactory) -> Callable[[bytes], tuple]:
    """Extractor of the leaves ``fields`` through mcap_ros2's decoder (any ros2msg schema).

    Parameters
    ----------
    schema : mcap.records.Schema
        The bag's Schema record.
    fields : sequence of str
        Dotted leaf paths, in the order of the returned tuple.
    factory : mcap_ros2.decoder.DecoderFactory
        Shared factory (it caches one decoder per schema id).
    """
    decode = factory.decoder_for("cdr", schema)
    paths = [field.split(".") for field in fields]

    def pick(value, parts):
        for part in parts:
            value = getattr(value, part)
        # Arrays come back as list, array.array, numpy or (uint8[]) bytes: one form, a tuple.
        if isinstance(value, (list, tuple, bytes, bytearray)):
            return tuple(value)
        if hasattr(value, "tolist"):
            return tuple(value.tolist())
        return value

    def extract(data: bytes) -> tuple:
        message = decode(data)
        return tuple(pick(message, parts) for parts in paths)

    return extract
