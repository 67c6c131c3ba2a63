"""The gaze CSV (docs/csv.md): one row per gaze, blink or head sample, and the conversions
between such rows and recorded frames. Pure: the commands (csv_export, csv_import) do the I/O."""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation

from gazelink.errors import UserError
from gazelink.protocol import codec
from gazelink.protocol.layout import SessionLayout
from gazelink.protocol.messages import (
    MAX_BLINK_NS,
    PROTOCOL_VERSION,
    BlinkEvent,
    Body,
    Eyes,
    GazeState,
    HeadPose,
    Hello,
    MessageType,
    TrackingState,
    display_name,
    point3,
)
from gazelink.protocol.recording import Record

S = 1_000_000_000
COLUMNS = (
    "time_s", "site", "kind", "seq",
    "fixation_x", "fixation_y", "fixation_z", "openness_left", "openness_right", "confidence",
    "tracking", "target", "blink_count",
    "blink_start_s", "blink_duration_s", "blink_eyes",
    "head_x", "head_y", "head_z", "head_qw", "head_qx", "head_qy", "head_qz",
)
GAZE_COLUMNS = ("fixation_x", "fixation_y", "fixation_z", "openness_left", "openness_right",
                "confidence", "tracking", "target", "blink_count")
BLINK_COLUMNS = ("blink_count", "blink_start_s", "blink_duration_s", "blink_eyes")
HEAD_COLUMNS = ("head_x", "head_y", "head_z", "head_qw", "head_qx", "head_qy", "head_qz")
KIND_COLUMNS = {"gaze": GAZE_COLUMNS, "blink": BLINK_COLUMNS, "head": HEAD_COLUMNS}
KIND_OF_TYPE = {MessageType.GAZE: "gaze", MessageType.BLINK: "blink", MessageType.HEAD: "head"}
#: Which column each message field fills (a 3- or 4-vector fills several, in order).
FIELD_COLUMNS: dict[str, dict[str, tuple[str, ...]]] = {
    "gaze": {"fixation": GAZE_COLUMNS[:3], "openness_left": ("openness_left",),
             "openness_right": ("openness_right",), "confidence": ("confidence",),
             "tracking": ("tracking",), "target": ("target",), "blink_count": ("blink_count",)},
    "blink": {"start_ns": ("blink_start_s",), "duration_ns": ("blink_duration_s",),
              "eyes": ("blink_eyes",), "blink_count": ("blink_count",)},
    "head": {"position": HEAD_COLUMNS[:3], "orientation": HEAD_COLUMNS[3:]},
}
OPTIONAL_COLUMNS = frozenset({"seq", "target"})
TRACKING_NAMES = {s.name.lower(): s for s in TrackingState}
EYES_NAMES = {e.name.lower(): e for e in Eyes}
#: An imported recording's clock: time_s 0 is this far in (so a blink that began shortly before
#: the first sample still has a non-negative start time).
IMPORT_EPOCH_NS = 10 * S
HELLO_PERIOD_NS = S
#: The largest time a recording (and a message's capture_ns) can hold: a signed 64-bit count.
MAX_NS = 2**63 - 1
MAX_SECONDS = Decimal(MAX_NS) / S


class CsvError(UserError, ValueError):
    """A row (or the header) that breaks docs/csv.md; `line` is 1-based, the header is line 1."""

    def __init__(self, path: str, line: int, reason: str) -> None:
        super().__init__(f"{path} line {line}: {reason}")
        self.line = line
        self.reason = reason


def format_ns(ns: int) -> str:
    """Nanoseconds as exact decimal seconds (9 decimals)."""
    sign = "-" if ns < 0 else ""
    q, r = divmod(abs(ns), S)
    return f"{sign}{q}.{r:09d}"


def _float(x: float) -> str:
    return repr(float(x))  # shortest string that reads back as the same float


# -- export ------------------------------------------------------------------------------------

@dataclass
class ExportCounts:
    rows: dict[str, int] = field(default_factory=dict)
    hellos: int = 0
    undecodable: int = 0


def rows_from_records(records: Iterable[Record], counts: ExportCounts) -> Iterator[dict[str, str]]:
    """A row per gaze, blink and head frame, in file order; time_s counts from the first of
    them. Hello frames (presence, not samples) and frames that do not decode are counted only."""
    base: int | None = None
    for rec in records:
        try:
            frame = codec.decode_frame(rec.payload)
        except codec.DecodeError:
            counts.undecodable += 1
            continue
        body, packet = frame.packet.body, frame.packet
        kind = KIND_OF_TYPE.get(packet.type)
        if kind is None:
            counts.hellos += isinstance(body, Hello)
            continue
        if base is None:
            base = rec.recv_ns
        row = dict.fromkeys(COLUMNS, "")
        row.update(time_s=format_ns(rec.recv_ns - base), site=frame.site_id, kind=kind, seq=str(packet.seq))
        if isinstance(body, GazeState):
            row.update(zip(GAZE_COLUMNS[:3], map(_float, body.fixation), strict=True))
            row.update(openness_left=_float(body.openness_left), openness_right=_float(body.openness_right),
                       confidence=_float(body.confidence), tracking=TrackingState(body.tracking).name.lower(),
                       target=body.target, blink_count=str(body.blink_count))
        elif isinstance(body, BlinkEvent):
            # the blink's start keeps its distance from its message's capture time
            start = rec.recv_ns - base + body.start_ns - packet.capture_ns
            row.update(blink_count=str(body.blink_count), blink_start_s=format_ns(start),
                       blink_duration_s=format_ns(body.duration_ns), blink_eyes=Eyes(body.eyes).name.lower())
        elif isinstance(body, HeadPose):
            row.update(zip(HEAD_COLUMNS, map(_float, body.position + body.orientation), strict=True))
        counts.rows[kind] = counts.rows.get(kind, 0) + 1
        yield row


# -- import ------------------------------------------------------------------------------------

class _Row:
    """One data row being parsed: every failure names the file, the line and the column."""

    def __init__(self, path: str, line: int, values: dict[str, str]) -> None:
        self.path, self.line, self.values = path, line, values

    def fail(self, reason: str) -> CsvError:
        return CsvError(self.path, self.line, reason)

    def text(self, col: str) -> str:
        return self.values[col].strip()

    def ident(self, col: str) -> str:
        """An id column: only spaces are trimmed, so a quoted "b\\n" stays wrong and is refused."""
        return self.values[col].strip(" ")

    def ns(self, col: str) -> int:
        raw = self.text(col)
        try:
            value = Decimal(raw)
        except InvalidOperation:
            raise self.fail(f"{col} {raw!r} is not a number of seconds") from None
        if not value.is_finite():
            raise self.fail(f"{col} {raw!r} is not a finite number")
        if abs(value) > MAX_SECONDS:  # beyond a recording's clock; also keeps Decimal's precision
            raise self.fail(f"{col} {raw} is beyond a recording's clock (2^63 ns, 292 years)")
        return int((value * S).quantize(Decimal(1), rounding=ROUND_HALF_EVEN))

    def number(self, col: str) -> float:
        raw = self.text(col)
        try:
            value = float(raw)
        except ValueError:
            raise self.fail(f"{col} {raw!r} is not a number") from None
        if value != value or value in (float("inf"), float("-inf")):
            raise self.fail(f"{col} {raw!r} is not a finite number")
        return value

    def count(self, col: str) -> int:
        raw = self.text(col)
        if not raw.isdigit():
            raise self.fail(f"{col} {raw!r} is not a whole number >= 0")
        return int(raw)

    def name(self, col: str, names: dict[str, TrackingState] | dict[str, Eyes]) -> int:
        raw = self.text(col)
        if raw not in names:
            raise self.fail(f"{col} {raw!r} is not one of {', '.join(names)}")
        return int(names[raw])


def _body(row: _Row, kind: str) -> Body:
    if kind == "gaze":
        fixation = point3(row.number(c) for c in GAZE_COLUMNS[:3])
        return GazeState(fixation, row.number("openness_left"), row.number("openness_right"),
                         row.number("confidence"), TrackingState(row.name("tracking", TRACKING_NAMES)),
                         row.ident("target"), row.count("blink_count"))
    if kind == "blink":
        start = row.ns("blink_start_s")
        duration = row.ns("blink_duration_s")
        if not 0 <= duration <= MAX_BLINK_NS:
            raise row.fail(f"blink_duration_s {row.text('blink_duration_s')} is not in 0..{MAX_BLINK_NS // S} s")
        if IMPORT_EPOCH_NS + start > MAX_NS:
            raise row.fail(f"blink_start_s {row.text('blink_start_s')} is beyond a recording's clock (2^63 ns)")
        if IMPORT_EPOCH_NS + start < 0:
            raise row.fail(f"blink_start_s {row.text('blink_start_s')} is more than "
                           f"{IMPORT_EPOCH_NS // S} s before time 0")
        return BlinkEvent(IMPORT_EPOCH_NS + start, duration, Eyes(row.name("blink_eyes", EYES_NAMES)),
                          row.count("blink_count"))
    position = point3(row.number(c) for c in HEAD_COLUMNS[:3])
    qw, qx, qy, qz = (row.number(c) for c in HEAD_COLUMNS[3:])
    return HeadPose(position, (qw, qx, qy, qz))


_AT = re.compile(r" - at `\$\[(\d+)\](?:\[(\d+)\])?`")


def _explain(kind: str, detail: str) -> str:
    """A codec complaint about field `$[i][j]` restated with the column it came from."""
    detail = detail.split(": ", 1)[1] if detail.startswith(f"{kind}: ") else detail
    m = _AT.search(detail)
    if not m:
        return detail
    fields = list(FIELD_COLUMNS[kind].items())
    i, j = int(m.group(1)), int(m.group(2) or 0)
    cols = fields[i][1] if i < len(fields) else (f"field {i}",)
    col = cols[min(j, len(cols) - 1)]
    return f"{col}: {detail[:m.start()].strip()}"


def check_header(path: str, header: list[str]) -> None:
    names = [h.strip() for h in header]
    missing = [c for c in COLUMNS if c not in names]
    extra = [c for c in names if c not in COLUMNS]
    dupes = sorted({c for c in names if names.count(c) > 1})
    if missing or extra or dupes:
        parts = ([f"missing column(s) {', '.join(missing)}"] if missing else []) + \
                ([f"unknown column(s) {', '.join(extra)}"] if extra else []) + \
                ([f"repeated column(s) {', '.join(dupes)}"] if dupes else [])
        raise CsvError(path, 1, "; ".join(parts) + " (see docs/csv.md)")


def frames_from_rows(path: str, header: list[str], rows: Iterable[tuple[int, list[str]]],
                     layout: SessionLayout) -> Iterator[tuple[int, bytes]]:
    """(recv_ns, frame) for each row, in order, plus a hello for each site at its first row and
    every second after. Raises CsvError at the first row that breaks docs/csv.md."""
    check_header(path, header)
    names = [h.strip() for h in header]
    known_sites = {s.id: s for s in layout.sites}
    seqs: dict[tuple[str, MessageType], int] = {}
    next_hello: dict[str, int] = {}
    last_time: int | None = None
    for line, values in rows:
        if not any(v.strip() for v in values):
            continue  # a blank line
        if len(values) != len(names):
            raise CsvError(path, line, f"{len(values)} values, the header has {len(names)} columns")
        row = _Row(path, line, dict(zip(names, values, strict=True)))
        kind = row.text("kind")
        if kind not in KIND_COLUMNS:
            raise row.fail(f"kind {kind!r} is not one of gaze, blink, head")
        site_id = row.ident("site")
        if site_id not in known_sites:
            raise row.fail(f"site {site_id!r} is not in the session layout "
                           f"({', '.join(known_sites)}; choose one with --layout)")
        wanted = KIND_COLUMNS[kind]
        for col in COLUMNS[4:]:
            if col in wanted and col not in OPTIONAL_COLUMNS and not row.text(col):
                raise row.fail(f"{col} is empty; a {kind} row needs {', '.join(wanted)}")
            if col not in wanted and row.text(col):
                raise row.fail(f"{col} must be empty in a {kind} row")
        t = row.ns("time_s")
        if t < -IMPORT_EPOCH_NS:
            raise row.fail(f"time_s {row.text('time_s')} is more than {IMPORT_EPOCH_NS // S} s before 0")
        if last_time is not None and t < last_time:
            raise row.fail(f"time_s {row.text('time_s')} is before the previous row's {format_ns(last_time)}")
        if IMPORT_EPOCH_NS + t > MAX_NS:
            raise row.fail(f"time_s {row.text('time_s')} is beyond a recording's clock (2^63 ns, 292 years)")
        last_time = t
        recv = IMPORT_EPOCH_NS + t
        body = _body(row, kind)
        if recv >= next_hello.get(site_id, recv):
            site = known_sites[site_id]
            hello = Hello(site.id, display_name(site.display_name), PROTOCOL_VERSION, site.seat.name)
            yield recv, _encode(site_id, hello, seqs, None, recv)
            next_hello[site_id] = recv + HELLO_PERIOD_NS
        seq = row.count("seq") if row.text("seq") else None
        if seq is not None and seq >= 2**32:
            raise row.fail(f"seq {seq} does not fit in 32 bits")
        frame = _encode(site_id, body, seqs, seq, recv)
        try:
            codec.decode_frame(frame)
        except codec.DecodeError as exc:
            raise row.fail(_explain(kind, exc.detail)) from None
        yield recv, frame


def _encode(site_id: str, body: Body, seqs: dict[tuple[str, MessageType], int], seq: int | None,
            capture_ns: int) -> bytes:
    """A frame; without a given `seq`, the next of this site's and kind's own numbering."""
    key = (site_id, body.TYPE)
    n = seqs.get(key, 0) if seq is None else seq
    seqs[key] = (n + 1) % 2**32
    return codec.encode_frame(site_id, body, n, capture_ns)
