"""docs/protocol.md and the code say the same thing: this test reads its expectations from the
spec's own tables and examples (header layout, field table, limits, error codes, which error
wins, golden vectors), so neither can change without the other."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import msgspec
import pytest

from gazelink.protocol import codec
from gazelink.protocol.messages import BODY_TYPES, MessageType

SPEC = (Path(__file__).parents[2] / "docs" / "protocol.md").read_text(encoding="utf-8")
GOLDEN = Path(__file__).parents[1] / "golden" / "wire"


def table(first_header: str) -> list[list[str]]:
    """The rows of the markdown table whose header row starts with `| first_header |`."""
    lines = SPEC.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {first_header} |"))
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


def _num(text: str) -> float | int:
    text = text.replace("−", "-")
    return int(text) if re.fullmatch(r"-?\d+", text) else float(text)


# -- the header --------------------------------------------------------------------------------

def test_the_header_table_is_the_struct():
    rows = table("offset")
    sizes = {"4s": 4, "B": 1, "H": 2, "I": 4, "q": 8}
    fmt = re.findall(r"4s|[BHIq]", codec.HEADER.format)
    offset = 0
    assert len(rows) == len(fmt)
    for row, code in zip(rows, fmt, strict=True):
        assert int(row[0]) == offset and int(row[1]) == sizes[code], row
        offset += sizes[code]
    assert offset == codec.HEADER_SIZE == int(re.search(r"fixed (\d+)-byte header", SPEC).group(1))


def test_the_size_limits():
    m = re.search(r"at most\s+\*\*(\d+) bytes\*\*, a frame at most \*\*(\d+)\*\* \(topic ≤ (\d+)", SPEC)
    assert (int(m.group(1)), int(m.group(2)), int(m.group(3))) == \
        (codec.MAX_MESSAGE_SIZE, codec.MAX_FRAME_SIZE, codec.MAX_TOPIC_SIZE)


def test_the_error_codes():
    m = re.search(r"## Validation.*?\n\n`truncated`(.*?)\(any field", SPEC, re.S)
    listed = re.findall(r"`([a-z_]+)`", "`truncated`" + m.group(1) + SPEC[m.end():m.end() + 400])
    assert set(codec.DECODE_ERROR_CODES) <= set(listed) | {"bad_topic"}
    assert set(listed) - {"unknown_site"} == set(codec.DECODE_ERROR_CODES)


# -- the field table ---------------------------------------------------------------------------

TYPE_OF = {"hello": MessageType.HELLO, "gaze": MessageType.GAZE, "blink": MessageType.BLINK,
           "head": MessageType.HEAD, "clock request": MessageType.CLOCK_REQUEST,
           "clock response": MessageType.CLOCK_RESPONSE}
#: A valid body of each type, chosen so that each field can reach both ends of its range alone.
BASE = {
    MessageType.HELLO: ["a", "Site A", 1, "south"],
    MessageType.GAZE: [[0.0, 1.2, -0.8], 1.0, 0.75, 0.9, 2, "b", 12],
    MessageType.BLINK: [1_000_000_000, 200_000_000, 3, 13],
    MessageType.HEAD: [[0.0, 1.2, 0.8], [1.0, 0.0, 0.0, 0.0]],
    MessageType.CLOCK_REQUEST: ["b", 7],
    MessageType.CLOCK_RESPONSE: [7, 0, 0, 2**63 - 1],
}
FIELDS = [(TYPE_OF[r[0].rsplit(" (", 1)[0]], int(r[1]), r[2], r[3], r[4]) for r in table("type")]


def _decode(mtype: MessageType, body: list) -> str | None:
    """None if the message decodes, else its error code."""
    payload = msgspec.msgpack.encode(body)
    data = codec.HEADER.pack(codec.MAGIC, 1, int(mtype), len(payload), 0, 0) + payload
    try:
        codec.decode_message(data)
    except codec.DecodeError as exc:
        return exc.code
    return None


def _with(mtype: MessageType, index: int, value: object, element: int | None = None) -> list:
    body = [list(v) if isinstance(v, list) else v for v in BASE[mtype]]
    if element is None:
        body[index] = value
    else:
        body[index][element] = value
    return body


def test_the_field_table_names_every_field_in_wire_order():
    for mtype, cls in BODY_TYPES.items():
        listed = [(i, name) for t, i, name, _, _ in FIELDS if t == mtype]
        assert [name for _, name in listed] == list(cls.__struct_fields__), mtype
        assert [i for i, _ in listed] == list(range(len(cls.__struct_fields__)))
    for mtype in BODY_TYPES:
        assert _decode(mtype, BASE[mtype]) is None, mtype


@pytest.mark.parametrize("mtype,index,name,form,values", FIELDS, ids=[f"{f[0].name}.{f[2]}" for f in FIELDS])
def test_each_field_takes_what_the_table_says_and_nothing_else(mtype, index, name, form, values):
    rule = values.split(";")[0].strip()
    element = 0 if rule.startswith("each ") else None
    rule = rule.removeprefix("each ")
    wrong_type = {"int": 1.5, "float": "x", "str": 5}[form.split()[-1]]
    assert _decode(mtype, _with(mtype, index, wrong_type, element)) == "invalid_field"
    if m := re.fullmatch(r"(−?[\d.]+)\.\.(−?[\d.]+)", rule):
        lo, hi = _num(m.group(1)), _num(m.group(2))
        step = 1 if isinstance(lo, int) and isinstance(hi, int) else 1e-4
        for ok in (lo, hi):
            assert _decode(mtype, _with(mtype, index, ok, element)) is None, (name, ok)
        for bad in (lo - step, hi + step):
            assert _decode(mtype, _with(mtype, index, bad, element)) == "invalid_field", (name, bad)
        if form.endswith("float"):
            assert _decode(mtype, _with(mtype, index, float("nan"), element)) == "invalid_field"
    elif m := re.fullmatch(r"one of ([\d, ]+)", rule):
        allowed = [int(v) for v in m.group(1).split(",")]
        for ok in allowed:
            assert _decode(mtype, _with(mtype, index, ok, element)) is None
        assert _decode(mtype, _with(mtype, index, max(allowed) + 1, element)) == "invalid_field"
    elif rule.startswith("site id") or rule == "seat name":
        for ok in ("a", "a" * 32) if rule != "seat name" else ("A", "a" * 32):
            assert _decode(mtype, _with(mtype, index, ok)) is None
        for bad in ("a\n", "a b", "a" * 33, "\n"):
            assert _decode(mtype, _with(mtype, index, bad)) == "invalid_field", (name, bad)
        if rule == "site id":
            assert _decode(mtype, _with(mtype, index, "")) == "invalid_field"
        if rule == 'site id or ""':
            assert _decode(mtype, _with(mtype, index, "")) is None
    elif m := re.fullmatch(r"at most (\d+) UTF-8 bytes", rule):
        n = int(m.group(1))
        assert _decode(mtype, _with(mtype, index, "x" * n)) is None
        assert _decode(mtype, _with(mtype, index, "é" * (n // 2))) is None
        assert _decode(mtype, _with(mtype, index, "é" * (n // 2) + "x")) == "invalid_field"
        assert _decode(mtype, _with(mtype, index, "x" * (n + 1))) == "invalid_field"
    else:
        pytest.fail(f"the test does not understand the rule {values!r}")


def test_the_extra_rules_after_the_ranges():
    # orientation: the norm decides, not the component bound
    head = MessageType.HEAD
    assert _decode(head, _with(head, 1, [0.0, 0.0, 1.00005, 0.0])) is None
    assert _decode(head, _with(head, 1, [0.7075, 0.0, 0.7075, 0.0])) is None  # |q| = 1.00057
    assert _decode(head, _with(head, 1, [0.9, 0.0, 0.0, 0.0])) == "invalid_field"
    tol = float(re.search(r"norm within ([\d.]+) of 1", SPEC).group(1))
    assert _decode(head, _with(head, 1, [1.0 + tol * 0.9, 0.0, 0.0, 0.0])) is None
    assert _decode(head, _with(head, 1, [1.0 - tol * 1.1, 0.0, 0.0, 0.0])) == "invalid_field"
    # t3 at least t2
    resp = MessageType.CLOCK_RESPONSE
    assert _decode(resp, [7, 0, 10, 9]) == "invalid_field" and _decode(resp, [7, 0, 10, 10]) is None


def test_decoders_accept_any_number_form_for_floats_and_any_int_form_for_ints():
    gaze = MessageType.GAZE
    as_int = _with(gaze, 1, 1)  # openness 1 as an integer
    assert _decode(gaze, as_int) is None
    f32 = msgspec.msgpack.encode(BASE[gaze]).replace(b"\xcb\x3f\xe8\x00\x00\x00\x00\x00\x00", b"\xca\x3f\x40\x00\x00")
    data = codec.HEADER.pack(codec.MAGIC, 1, 2, len(f32), 0, 0) + f32
    assert codec.decode_message(data).body.openness_right == 0.75  # float32 0.75
    wide = msgspec.msgpack.encode(BASE[gaze])[:-1] + b"\xce\x00\x00\x00\x0c"  # blink_count 12 as u32
    data = codec.HEADER.pack(codec.MAGIC, 1, 2, len(wide), 0, 0) + wide
    assert codec.decode_message(data).body.blink_count == 12
    assert codec.encode_message(codec.decode_message(data).body, 0, 0)[-1:] == b"\x0c"  # written smallest


# -- which error wins --------------------------------------------------------------------------

def _probe(rule: int) -> tuple[bytes, bool]:
    """A frame (True) or message (False) that breaks the rule of that row of the order table."""
    good = codec.encode_message(codec.decode_message((GOLDEN / "gaze.bin").read_bytes()).body, 1, 2)
    payload = good[codec.HEADER_SIZE:]

    def header(magic=codec.MAGIC, version=1, mtype=2, body_len=len(payload), capture=2):
        return struct.pack("<4sBBHIq", magic, version, mtype, body_len, 1, capture)

    probes: dict[int, tuple[bytes, bool]] = {
        1: (good + b"\x00" * 600, False),
        2: (b"gaze.A\x00" + good, True),
        3: (good[:10], False),
        4: (header(magic=b"XXXX") + payload, False),
        5: (header(version=9) + payload, False),
        6: (header(mtype=99) + payload, False),
        7: (good[:-3], False),
        8: (good + b"\x00", False),
        9: (header(capture=-1) + payload, False),
        10: (b"blink.a\x00" + good, True),
    }
    return probes[rule]


ORDER = [(int(r[0]), r[1]) for r in table("order")]


def test_each_row_of_the_order_table_has_its_code():
    for rule, code in ORDER:
        data, is_frame = _probe(rule)
        with pytest.raises(codec.DecodeError) as err:
            (codec.decode_frame if is_frame else codec.decode_message)(data)
        assert err.value.code == code, (rule, code)


def test_when_two_rules_are_broken_the_earlier_row_wins():
    good = (GOLDEN / "gaze.bin").read_bytes()
    payload = good[codec.HEADER_SIZE:]
    code_of = dict(ORDER)

    def msg(magic=codec.MAGIC, version=1, mtype=2, body_len=len(payload), capture=2, tail=b""):
        return struct.pack("<4sBBHIq", magic, version, mtype, body_len, 1, capture) + payload + tail

    pairs = [  # (message, the two rows it breaks)
        (msg(magic=b"XXXX", version=9), 4, 5),
        (msg(version=9, mtype=99), 5, 6),
        (msg(mtype=99, body_len=400), 6, 7),
        (msg(capture=-1, tail=b"\x00"), 8, 9),
        (msg(body_len=400, capture=-1), 7, 9),
        (msg(magic=b"XXXX", tail=b"\x00" * 600), 1, 4),
    ]
    for data, a, b in pairs:
        with pytest.raises(codec.DecodeError) as err:
            codec.decode_message(data)
        assert err.value.code == code_of[min(a, b)], (a, b)


# -- the golden vectors ------------------------------------------------------------------------

def _hex_blocks() -> list[bytes]:
    blocks = re.findall(r"```\n(.*?)```", SPEC[SPEC.index("## Golden vectors"):], re.S)
    out = []
    for block in blocks:
        words = [line.strip().split("  ")[0] for line in block.splitlines()]  # after two spaces: a label
        out.append(bytes.fromhex("".join(w.replace(" ", "") for w in words)))
    return out


def test_the_spec_examples_are_the_golden_vectors_byte_for_byte():
    gaze_frame, blink = _hex_blocks()
    assert gaze_frame == (GOLDEN / "frame_gaze_a.bin").read_bytes()
    assert blink == (GOLDEN / "blink.bin").read_bytes()
    frame = codec.decode_frame(gaze_frame)
    assert frame.site_id == "a" and frame.packet.seq == 1 and frame.packet.capture_ns == 5
    g = frame.packet.body
    assert g.fixation == (0.0, 1.2, -0.8) and (g.openness_left, g.openness_right, g.confidence) == (1.0, 0.75, 0.9)
    assert g.target == "b" and g.blink_count == 12
    b = codec.decode_message(blink)
    assert (b.seq, b.capture_ns) == (42, 1_234_567_890_123)
    assert (b.body.start_ns, b.body.duration_ns, int(b.body.eyes), b.body.blink_count) == (10**9, 2 * 10**8, 3, 13)
