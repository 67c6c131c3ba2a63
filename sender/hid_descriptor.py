"""USB HID report descriptors: parse the descriptor bytes into report layouts (which field sits
at which bit of which report), then decode report bytes into values per usage.

Follows the HID 1.11 device class definition: short items (Main, Global, Local), long items
skipped, Push/Pop of the global state, report ids, little-endian bit packing with the first field
in the least significant bits. A field is signed when its logical minimum is negative.
Usages are kept as 32-bit extended usages, `page << 16 | id`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

from gazelink.errors import UserError

# the limits Linux's HID core uses too; a descriptor beyond them is broken, not big
MAX_REPORT_SIZE_BITS = 256
MAX_REPORT_COUNT = 12288
MAX_USAGES_PER_ITEM = 12288
MAX_COLLECTION_DEPTH = 64
MAX_PUSH_DEPTH = 16


class DescriptorError(UserError, ValueError):
    """The report descriptor bytes are malformed; the message names the byte offset."""


class ReportMismatch(ValueError):
    """A report's bytes do not fit the descriptor (unknown report id, wrong length)."""


class ReportKind(enum.Enum):
    INPUT = "input"
    OUTPUT = "output"
    FEATURE = "feature"


class CollectionType(enum.IntEnum):
    PHYSICAL = 0
    APPLICATION = 1
    LOGICAL = 2
    REPORT = 3
    NAMED_ARRAY = 4
    USAGE_SWITCH = 5
    USAGE_MODIFIER = 6


# Main item flag bits (HID 1.11 §6.2.2.5)
FLAG_CONSTANT = 1 << 0
FLAG_VARIABLE = 1 << 1
FLAG_RELATIVE = 1 << 2
FLAG_WRAP = 1 << 3
FLAG_NONLINEAR = 1 << 4
FLAG_NO_PREFERRED = 1 << 5
FLAG_NULL_STATE = 1 << 6
FLAG_VOLATILE = 1 << 7
FLAG_BUFFERED_BYTES = 1 << 8

_MAIN_KINDS = {0x8: ReportKind.INPUT, 0x9: ReportKind.OUTPUT, 0xB: ReportKind.FEATURE}
_TAG_COLLECTION, _TAG_END_COLLECTION = 0xA, 0xC
_TYPE_MAIN, _TYPE_GLOBAL, _TYPE_LOCAL = 0, 1, 2
_LONG_ITEM_PREFIX = 0xFE

# Unit nibbles after the system nibble: length, mass, time, temperature, current, luminous intensity
_UNIT_DIMENSIONS = ("length", "mass", "time", "temperature", "current", "luminous")
# size of each system's base unit in SI base units (metre, kilogram, second, kelvin, ampere, candela)
_UNIT_SYSTEMS: dict[int, tuple[float, ...]] = {
    1: (0.01, 0.001, 1.0, 1.0, 1.0, 1.0),  # SI linear: cm, g, s, K, A, cd
    2: (1.0, 0.001, 1.0, 1.0, 1.0, 1.0),  # SI rotation: rad
    3: (0.0254, 14.5939029, 1.0, 5 / 9, 1.0, 1.0),  # English linear: inch, slug, s, °F
    4: (math.pi / 180, 14.5939029, 1.0, 5 / 9, 1.0, 1.0),  # English rotation: degree
}


def _signed(value: int, bits: int) -> int:
    """Two's complement reading of the low `bits` bits of `value`."""
    value &= (1 << bits) - 1
    return value - (1 << bits) if value >> (bits - 1) else value


def unit_dimensions(unit: int) -> dict[str, int]:
    """The exponent of each base dimension in a HID Unit value, e.g. 0x1001 → {'time': 1}."""
    return {name: e for i, name in enumerate(_UNIT_DIMENSIONS)
            if (e := _signed(unit >> (4 * (i + 1)), 4))}


def unit_si_factor(unit: int, exponent: int) -> float | None:
    """What one physical unit step is worth in SI base units (metre, second, ...);
    None when the field declares no unit or a vendor/unknown unit system."""
    system = unit & 0xF
    dims = unit_dimensions(unit)
    if system not in _UNIT_SYSTEMS or not dims:
        return None
    bases = _UNIT_SYSTEMS[system]
    factor = 10.0 ** exponent
    for i, name in enumerate(_UNIT_DIMENSIONS):
        factor *= bases[i] ** dims.get(name, 0)
    return factor


@dataclass(frozen=True)
class Field:
    """One Input/Output/Feature main item: `count` values of `bit_size` bits each."""

    kind: ReportKind
    report_id: int  # 0 when the descriptor uses no report ids
    bit_offset: int  # from the first bit after the report-id byte
    bit_size: int
    count: int
    flags: int
    #: Variable field: the usage of each value (len == count). Array field: the usages an index
    #: selects (index − logical_min). Empty for padding.
    usages: tuple[int, ...]
    collections: tuple[int, ...]  # usages of the enclosing collections, outermost first
    logical_min: int
    logical_max: int
    physical_min: int
    physical_max: int
    unit: int
    unit_exponent: int

    @property
    def is_constant(self) -> bool:
        return bool(self.flags & FLAG_CONSTANT)

    @property
    def is_variable(self) -> bool:
        return bool(self.flags & FLAG_VARIABLE)

    @property
    def has_null_state(self) -> bool:
        return bool(self.flags & FLAG_NULL_STATE)

    @property
    def signed(self) -> bool:
        return self.logical_min < 0

    def in_range(self, value: int) -> bool:
        return self.logical_min <= value <= self.logical_max

    def physical(self, value: int) -> float:
        """The logical value mapped onto the physical range (identity when none is declared)."""
        if (self.physical_min, self.physical_max) == (0, 0) or self.logical_max == self.logical_min:
            return float(value)
        span = (self.physical_max - self.physical_min) / (self.logical_max - self.logical_min)
        return self.physical_min + (value - self.logical_min) * span

    def si_factor(self) -> float | None:
        return unit_si_factor(self.unit, self.unit_exponent)

    def si_value(self, value: int) -> float | None:
        """The value in SI base units (metres, seconds, ...), or None without a declared unit."""
        factor = self.si_factor()
        return None if factor is None else self.physical(value) * factor


@dataclass(frozen=True)
class ReportLayout:
    """Every field of one report (kind + report id), in bit order."""

    kind: ReportKind
    report_id: int
    fields: tuple[Field, ...]
    bit_length: int

    @property
    def byte_length(self) -> int:
        """Data bytes, not counting the report-id byte."""
        return (self.bit_length + 7) // 8


@dataclass(frozen=True)
class FieldValue:
    """One decoded value. For array fields `usage` is the selected usage and `value` its index."""

    field: Field
    index: int  # position within the field (0..count-1)
    usage: int
    bits: int  # the raw bits, unsigned
    value: int  # the logical value (sign-extended when the field is signed)

    @property
    def in_range(self) -> bool:
        return self.field.in_range(self.value)


@dataclass(frozen=True)
class DecodedReport:
    layout: ReportLayout
    values: tuple[FieldValue, ...]

    @cached_property
    def _by_usage(self) -> dict[int, list[FieldValue]]:
        index: dict[int, list[FieldValue]] = {}
        for v in self.values:
            index.setdefault(v.usage, []).append(v)
        return index

    def find_all(self, usage: int, within: int | None = None) -> list[FieldValue]:
        """Values with this usage, optionally only those inside a collection with usage `within`."""
        hits = self._by_usage.get(usage, [])
        return hits if within is None else [v for v in hits if within in v.field.collections]

    def find(self, usage: int, within: int | None = None) -> FieldValue | None:
        hits = self.find_all(usage, within)
        return hits[0] if hits else None


@dataclass(frozen=True)
class ReportDescriptor:
    reports: tuple[ReportLayout, ...]
    uses_report_ids: bool
    applications: tuple[int, ...]  # usages of the top-level application collections

    def layout(self, kind: ReportKind, report_id: int = 0) -> ReportLayout:
        for r in self.reports:
            if r.kind is kind and r.report_id == report_id:
                return r
        known = ", ".join(f"0x{r.report_id:02x}" for r in self.reports if r.kind is kind) or "none"
        raise ReportMismatch(f"unknown {kind.value} report id 0x{report_id:02x} (descriptor has {known})")

    def layouts(self, kind: ReportKind) -> list[ReportLayout]:
        return [r for r in self.reports if r.kind is kind]

    def max_length(self, kind: ReportKind) -> int:
        """Longest report of this kind in bytes, report-id byte included when ids are used."""
        return max((r.byte_length for r in self.layouts(kind)), default=0) + self.uses_report_ids

    def decode(self, kind: ReportKind, data: bytes | Sequence[int]) -> DecodedReport:
        """Decode one report as the device sends it: with its report-id byte first when the
        descriptor uses report ids, without one otherwise."""
        data = bytes(data)
        if self.uses_report_ids:
            if not data:
                raise ReportMismatch(f"empty {kind.value} report")
            report_id, payload = data[0], data[1:]
        else:
            report_id, payload = 0, data
        layout = self.layout(kind, report_id)
        if len(payload) != layout.byte_length:
            raise ReportMismatch(f"{kind.value} report 0x{report_id:02x}: {len(payload)} data bytes, "
                                 f"the descriptor says {layout.byte_length}")
        return decode_payload(layout, payload)


def decode_payload(layout: ReportLayout, payload: bytes) -> DecodedReport:
    """Decode a report's data bytes (no report-id byte) with its layout."""
    bits_all = int.from_bytes(payload, "little")
    values: list[FieldValue] = []
    for f in layout.fields:
        if not f.usages:
            continue  # padding
        mask = (1 << f.bit_size) - 1
        for i in range(f.count):
            bits = (bits_all >> (f.bit_offset + i * f.bit_size)) & mask
            value = _signed(bits, f.bit_size) if f.signed else bits
            if f.is_variable:
                values.append(FieldValue(f, i, f.usages[i], bits, value))
            else:
                slot = value - f.logical_min
                if f.in_range(value) and 0 <= slot < len(f.usages):
                    values.append(FieldValue(f, i, f.usages[slot], bits, value))
    return DecodedReport(layout, tuple(values))


def encode_payload(layout: ReportLayout, values: dict[int, int], base: bytes | None = None) -> bytes:
    """Pack values by usage into a report's data bytes (no report-id byte). Bits not named keep
    their value from `base` (the report as last read, for a read-modify-write), else 0.
    Only variable fields are written."""
    if base is not None and len(base) != layout.byte_length:
        raise ReportMismatch(f"{layout.kind.value} report 0x{layout.report_id:02x}: {len(base)} data bytes, "
                             f"the descriptor says {layout.byte_length}")
    bits_all = int.from_bytes(base, "little") if base else 0
    for f in layout.fields:
        if not f.is_variable:
            continue
        mask = (1 << f.bit_size) - 1
        for i, usage in enumerate(f.usages):
            if usage in values:
                v = values[usage]
                if not f.in_range(v):
                    raise ValueError(f"usage 0x{usage:08x}: {v} is outside {f.logical_min}..{f.logical_max}")
                shift = f.bit_offset + i * f.bit_size
                bits_all = (bits_all & ~(mask << shift)) | (v & mask) << shift
    return bits_all.to_bytes(layout.byte_length, "little")


@dataclass
class _Globals:
    usage_page: int = 0
    logical_min: int = 0
    logical_max_signed: int = 0
    logical_max_unsigned: int = 0
    physical_min: int = 0
    physical_max_signed: int = 0
    physical_max_unsigned: int = 0
    unit_exponent: int = 0
    unit: int = 0
    report_size: int = 0
    report_count: int = 0
    report_id: int = 0


@dataclass
class _Locals:
    usages: list[int] = field(default_factory=list)
    usage_min: int | None = None


class _Parser:
    def __init__(self, data: bytes) -> None:
        self.data = data
        self.g = _Globals()
        self.stack: list[_Globals] = []
        self.locals = _Locals()
        self.collections: list[int] = []
        self.applications: list[int] = []
        self.fields: dict[tuple[ReportKind, int], list[Field]] = {}
        self.offsets: dict[tuple[ReportKind, int], int] = {}
        self.uses_report_ids = False
        self.first_unnumbered: int | None = None  # byte of the first data item without a report id
        self.pos = 0

    def fail(self, message: str) -> DescriptorError:
        return DescriptorError(f"report descriptor: byte {self.pos}: {message}")

    def run(self) -> ReportDescriptor:
        data = self.data
        while self.pos < len(data):
            prefix = data[self.pos]
            if prefix == _LONG_ITEM_PREFIX:
                if self.pos + 2 >= len(data):
                    raise self.fail("long item header runs past the end")
                size = 3 + data[self.pos + 1]
                if self.pos + size > len(data):
                    raise self.fail(f"long item needs {size} bytes, {len(data) - self.pos} left")
                self.pos += size  # no long item tags are defined; skip
                continue
            size = (0, 1, 2, 4)[prefix & 0x3]
            if self.pos + 1 + size > len(data):
                raise self.fail(f"item 0x{prefix:02x} needs {size} data bytes, {len(data) - self.pos - 1} left")
            raw = data[self.pos + 1:self.pos + 1 + size]
            unsigned = int.from_bytes(raw, "little")
            signed = _signed(unsigned, 8 * size) if size else 0
            item_type, tag = (prefix >> 2) & 0x3, prefix >> 4
            if item_type == _TYPE_MAIN:
                self.main(tag, unsigned)
            elif item_type == _TYPE_GLOBAL:
                self.global_item(tag, unsigned, signed, size)
            elif item_type == _TYPE_LOCAL:
                self.local_item(tag, unsigned, size)
            # item type 3 (reserved) other than the long-item prefix: ignored
            self.pos += 1 + size
        if self.collections:
            raise self.fail(f"{len(self.collections)} collection(s) not closed at the end")
        if self.uses_report_ids and self.first_unnumbered is not None:
            # every report then starts with its id byte; id 0 is reserved, so such an item is lost
            self.pos = self.first_unnumbered
            raise self.fail("main item before the first Report ID of a descriptor that uses report ids")
        reports = tuple(
            ReportLayout(kind, rid, tuple(fs), self.offsets[(kind, rid)])
            for (kind, rid), fs in self.fields.items())
        return ReportDescriptor(reports, self.uses_report_ids, tuple(self.applications))

    def extended(self, unsigned: int, size: int) -> int:
        return unsigned if size == 4 else (self.g.usage_page << 16) | unsigned

    def global_item(self, tag: int, unsigned: int, signed: int, size: int) -> None:
        g = self.g
        if tag == 0x0:
            g.usage_page = unsigned & 0xFFFF
        elif tag == 0x1:
            g.logical_min = signed
        elif tag == 0x2:
            g.logical_max_signed, g.logical_max_unsigned = signed, unsigned
        elif tag == 0x3:
            g.physical_min = signed
        elif tag == 0x4:
            g.physical_max_signed, g.physical_max_unsigned = signed, unsigned
        elif tag == 0x5:
            # HID 1.11 codes the exponent as a 4-bit two's complement nibble
            g.unit_exponent = _signed(unsigned, 4) if size == 1 and unsigned < 16 else signed
        elif tag == 0x6:
            g.unit = unsigned
        elif tag == 0x7:
            if unsigned > MAX_REPORT_SIZE_BITS:
                raise self.fail(f"Report Size {unsigned} bits is above {MAX_REPORT_SIZE_BITS}")
            g.report_size = unsigned
        elif tag == 0x8:
            if not 1 <= unsigned <= 255:
                raise self.fail(f"Report ID {unsigned} is outside 1..255")
            g.report_id = unsigned
            self.uses_report_ids = True
        elif tag == 0x9:
            if unsigned > MAX_REPORT_COUNT:
                raise self.fail(f"Report Count {unsigned} is above {MAX_REPORT_COUNT}")
            g.report_count = unsigned
        elif tag == 0xA:
            if len(self.stack) >= MAX_PUSH_DEPTH:
                raise self.fail(f"Push nested deeper than {MAX_PUSH_DEPTH}")
            self.stack.append(replace(g))
        elif tag == 0xB:
            if not self.stack:
                raise self.fail("Pop without Push")
            self.g = self.stack.pop()

    def local_item(self, tag: int, unsigned: int, size: int) -> None:
        loc = self.locals
        if tag == 0x0:
            self.add_usages([self.extended(unsigned, size)])
        elif tag == 0x1:
            loc.usage_min = self.extended(unsigned, size)
        elif tag == 0x2:
            if loc.usage_min is None:
                raise self.fail("Usage Maximum without Usage Minimum")
            hi = self.extended(unsigned, size)
            if hi < loc.usage_min:
                raise self.fail(f"Usage Maximum 0x{hi:x} is below Usage Minimum 0x{loc.usage_min:x}")
            if hi - loc.usage_min >= MAX_USAGES_PER_ITEM:
                raise self.fail(f"usage range of {hi - loc.usage_min + 1} is above {MAX_USAGES_PER_ITEM}")
            self.add_usages(range(loc.usage_min, hi + 1))
            loc.usage_min = None
        # designator, string and delimiter items carry nothing a decoder needs

    def add_usages(self, usages: Iterable[int]) -> None:
        self.locals.usages.extend(usages)
        if len(self.locals.usages) > MAX_USAGES_PER_ITEM:
            raise self.fail(f"more than {MAX_USAGES_PER_ITEM} usages before one main item")

    def main(self, tag: int, flags: int) -> None:
        if tag == _TAG_COLLECTION:
            if len(self.collections) >= MAX_COLLECTION_DEPTH:
                raise self.fail(f"collections nested deeper than {MAX_COLLECTION_DEPTH}")
            usage = self.locals.usages[0] if self.locals.usages else 0
            if not self.collections and flags == CollectionType.APPLICATION:
                self.applications.append(usage)
            self.collections.append(usage)
        elif tag == _TAG_END_COLLECTION:
            if not self.collections:
                raise self.fail("End Collection without an open Collection")
            self.collections.pop()
        elif tag in _MAIN_KINDS:
            self.add_field(_MAIN_KINDS[tag], flags)
        self.locals = _Locals()  # local items last only until the next main item

    def add_field(self, kind: ReportKind, flags: int) -> None:
        g = self.g
        if g.report_id == 0 and self.first_unnumbered is None:
            self.first_unnumbered = self.pos
        key = (kind, g.report_id)
        offset = self.offsets.setdefault(key, 0)
        self.fields.setdefault(key, [])
        if g.report_size == 0 or g.report_count == 0:
            return
        lmin = g.logical_min
        # the maximum is stored signed, but many devices write e.g. 0xFF meaning 255: read it
        # unsigned when the minimum is not negative (what Linux and Windows do too)
        lmax = g.logical_max_signed if lmin < 0 else g.logical_max_unsigned
        pmin = g.physical_min
        pmax = g.physical_max_signed if pmin < 0 else g.physical_max_unsigned
        usages = tuple(self.locals.usages)
        if flags & FLAG_VARIABLE and usages:
            # fewer usages than values: the last one repeats (HID 1.11 §6.2.2.8)
            usages = (usages + (usages[-1],) * g.report_count)[:g.report_count]
        self.fields[key].append(Field(
            kind=kind, report_id=g.report_id, bit_offset=offset, bit_size=g.report_size,
            count=g.report_count, flags=flags, usages=usages, collections=tuple(self.collections),
            logical_min=lmin, logical_max=lmax, physical_min=pmin, physical_max=pmax,
            unit=g.unit, unit_exponent=g.unit_exponent))
        self.offsets[key] = offset + g.report_size * g.report_count


def parse_descriptor(data: bytes | Sequence[int]) -> ReportDescriptor:
    """Parse a HID report descriptor; raises DescriptorError naming the offending byte."""
    data = bytes(data)
    if not data:
        raise DescriptorError("report descriptor: empty")
    return _Parser(data).run()
