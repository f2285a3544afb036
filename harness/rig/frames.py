"""A frame's layout: which value travels in which bytes, and the sequence counter that tells a fresh frame from a
lost, repeated or late one.

Bench I/O is rarely float64 throughout: a field may be an integer with a scale and an offset (physical = raw *
scale + offset), as a DAQ card's counts are. Encoding clips to the field's range and to what its type holds, so a
frame never carries a value the bench was not promised; decoding refuses a frame of the wrong size or with a
non-finite value before any of it is used.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

# type name -> (struct code, integer range or None for a float)
TYPES: dict[str, tuple[str, tuple[int, int] | None]] = {
    "float64": ("d", None), "float32": ("f", None),
    "int8": ("b", (-2 ** 7, 2 ** 7 - 1)), "uint8": ("B", (0, 2 ** 8 - 1)),
    "int16": ("h", (-2 ** 15, 2 ** 15 - 1)), "uint16": ("H", (0, 2 ** 16 - 1)),
    "int32": ("i", (-2 ** 31, 2 ** 31 - 1)), "uint32": ("I", (0, 2 ** 32 - 1)),
}
ROLES = ("value", "sequence", "echo", "timestamp")  # echo: the sequence of the frame this one answers
MAX_DATAGRAM = 65507  # the largest UDP payload over IPv4


@dataclass(frozen=True)
class Field:
    role: str  # one of ROLES
    type: str  # one of TYPES
    offset: int  # in bytes, from the frame's start (the rig file's `at_byte`)
    source: str = ""  # a value field: the `instance.variable` it is read from on the sending side
    target: str = ""  # ... and written to on the receiving side
    scale: float = 1.0
    bias: float = 0.0  # the rig file's `offset`: physical = raw * scale + bias
    low: float = -math.inf  # a value field's range (encoding clips to it)
    high: float = math.inf

    @property
    def size(self) -> int:
        return struct.calcsize("<" + TYPES[self.type][0])


class Layout:
    """A frame: its fields at their offsets, in one byte order; `values` are the value fields' in order."""

    def __init__(self, fields: list[Field], byte_order: str = "little"):
        self.fields = list(fields)
        self.byte_order = byte_order
        self.size = max((f.offset + f.size for f in fields), default=0)
        prefix = "<" if byte_order == "little" else ">"
        self._structs = [(f, struct.Struct(prefix + TYPES[f.type][0])) for f in self.fields]
        self.values = [f for f in self.fields if f.role == "value"]
        self.sequence = next((f for f in self.fields if f.role == "sequence"), None)
        self.echo = next((f for f in self.fields if f.role == "echo"), None)
        self.timestamp = next((f for f in self.fields if f.role == "timestamp"), None)
        self.sequence_bits = 8 * self.sequence.size if self.sequence is not None else 0

    def overlaps(self) -> tuple[int, int] | None:
        """The first two fields (indices) whose bytes overlap, or None."""
        spans = sorted((f.offset, f.offset + f.size, i) for i, f in enumerate(self.fields))
        for (_, a1, i), (b0, _, j) in zip(spans, spans[1:]):
            if b0 < a1:
                return (min(i, j), max(i, j))
        return None

    def pack(self, values: list[float], sequence: int = 0, echo: int = 0, timestamp: float = 0.0) -> tuple[bytes, int]:
        """The frame carrying `values` (one per value field); and how many of them were clipped to their field's
        range or type. Non-finite values are the caller's to stop: they raise ValueError here."""
        buffer = bytearray(self.size)
        clipped = 0
        it = iter(values)
        for f, packer in self._structs:
            if f.role == "value":
                value = float(next(it))
                if not math.isfinite(value):
                    raise ValueError(f"{f.source or f.target}: {value!r} is not finite; it is never sent")
                raw, was_clipped = _encode(f, value)
                clipped += was_clipped
            elif f.role == "timestamp":
                raw = _encode(f, timestamp)[0]
            else:  # a counter wraps at its type's size
                raw = (echo if f.role == "echo" else sequence) % (1 << (8 * f.size))
            packer.pack_into(buffer, f.offset, raw)
        return bytes(buffer), clipped

    def unpack(self, data: bytes) -> tuple[int, int, float, list[float], bool] | None:
        """(sequence, echo, timestamp, values, whether every value is finite) of a frame; None when its size is
        not the layout's. A non-finite frame still tells its sequence number: it arrived, and is refused."""
        if len(data) != self.size:
            return None
        sequence = echo = 0
        timestamp = 0.0
        values = []
        finite = True
        for f, packer in self._structs:
            raw = packer.unpack_from(data, f.offset)[0]
            if f.role == "sequence":
                sequence = raw
            elif f.role == "echo":
                echo = raw
            else:
                value = raw * f.scale + f.bias if TYPES[f.type][1] is not None else float(raw)
                finite = finite and math.isfinite(value)
                if f.role == "timestamp":
                    timestamp = value
                else:
                    values.append(value)
        return sequence, echo, timestamp, values, finite


def _encode(f: Field, value: float) -> tuple[float | int, bool]:
    """The raw value of a physical one, clipped to the field's range and its type's; whether it was clipped."""
    bounded = min(max(value, f.low), f.high)
    integer = TYPES[f.type][1]
    if integer is None:
        if f.type == "float32":
            bounded = min(max(bounded, -3.4028234663852886e38), 3.4028234663852886e38)
        return bounded, bounded != value
    raw = round((bounded - f.bias) / f.scale)
    held = min(max(raw, integer[0]), integer[1])
    return held, bounded != value or held != raw


class SequenceTracker:
    """Counts what arrives by its sequence counter, which wraps at its type's size (serial-number arithmetic, as
    RFC 1982): a frame is new (its unwrapped number above every one seen), a duplicate (a number seen), or out of
    order (older than the newest seen, not seen before). `lost` is every number up to the newest seen that never
    arrived (a late frame, counted out of order, is not lost)."""

    def __init__(self, bits: int):
        self.modulus = 1 << bits
        self.newest: int | None = None  # unwrapped
        self.seen_recent: set[int] = set()  # the unwrapped numbers of the last `window` frames
        self.window = 4096
        self.received = 0  # distinct numbers received
        self.first: int | None = None

    def classify(self, raw: int) -> tuple[str, int]:
        """("new" | "duplicate" | "out_of_order", the unwrapped number)."""
        if self.newest is None:
            self.newest = self.first = raw
            self._note(raw)
            return "new", raw
        half = self.modulus // 2
        ahead = (raw - self.newest) % self.modulus
        number = self.newest + ahead if ahead < half else self.newest - (self.modulus - ahead)
        if number in self.seen_recent or (ahead == 0):
            return "duplicate", number
        if number < self.newest - self.window or (self.first is not None and number < self.first):
            return "out_of_order", number  # too old to tell: late, and never used
        self._note(number)
        if number > self.newest:
            self.newest = number
            return "new", number
        return "out_of_order", number

    def _note(self, number: int) -> None:
        self.seen_recent.add(number)
        self.received += 1
        if len(self.seen_recent) > 2 * self.window:
            floor = self.newest - self.window
            self.seen_recent = {n for n in self.seen_recent if n >= floor}

    @property
    def lost(self) -> int:
        if self.newest is None:
            return 0
        return (self.newest - self.first + 1) - self.received
