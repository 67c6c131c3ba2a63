"""Property tests of CSV import: any row is either one CsvError naming its line, or frames that
decode to finite values."""

from __future__ import annotations

import csv
import io

from hypothesis import given
from hypothesis import strategies as st

from gazelink.csv_io import COLUMNS, CsvError, frames_from_rows
from gazelink.protocol import codec
from gazelink.protocol.layout import load_layout
from tests.support.fuzz import PROPERTY_SETTINGS, all_finite

LAYOUT = load_layout()
GOOD = {"time_s": "0", "site": "a", "kind": "gaze", "fixation_x": "0", "fixation_y": "1.2", "fixation_z": "-0.35",
        "openness_left": "1", "openness_right": "1", "confidence": "0.9", "tracking": "tracking", "blink_count": "0"}
TOKENS = st.sampled_from(["", "0", "-0", "1", "-1", "0.5", "1e15", "-1e15", "1e400", "nan", "inf", "-inf", "1e-400",
                          "4294967296", "9223372036854775808", "99999999999999999999999", "gaze", "blink", "head",
                          "a", "b", "b\n", "\n", "both", "left", "fixation", "saccade", " 1 ", "0x10", "1_0", "١"])


@st.composite
def rows(draw: st.DrawFn) -> dict[str, str]:
    row = dict.fromkeys(COLUMNS, "") | GOOD
    for col in draw(st.lists(st.sampled_from(COLUMNS), max_size=5)):
        row[col] = draw(TOKENS | st.text(max_size=6))
    return row


@PROPERTY_SETTINGS
@given(st.lists(rows(), min_size=1, max_size=4))
def test_any_rows_are_one_named_error_or_good_frames(table):
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(COLUMNS)
    for row in table:
        w.writerow([row[c] for c in COLUMNS])
    reader = csv.reader(io.StringIO(buf.getvalue()))
    header = next(reader)
    try:
        frames = list(frames_from_rows("in.csv", header, ((reader.line_num, v) for v in reader), LAYOUT))
    except CsvError as exc:
        assert exc.line >= 2 and str(exc).startswith("in.csv line ")
        return
    for recv_ns, frame in frames:
        assert 0 <= recv_ns < 2**63
        assert all_finite(codec.decode_frame(frame).packet.body)
