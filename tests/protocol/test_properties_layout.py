"""Property tests of the layout reader: any edit of the bundled layout is a LayoutError naming
its key, or a layout whose every number is finite."""

from __future__ import annotations

import re

from hypothesis import given
from hypothesis import strategies as st

from gazelink.protocol.layout import LayoutError, default_layout_text, parse_layout
from tests.support.fuzz import PROPERTY_SETTINGS, all_finite

TEXT = default_layout_text()
VALUES = list(re.finditer(r"(?m)^(\s*[A-Za-z_]+\s*=\s*)(.+)$", TEXT))
REPLACEMENTS = st.sampled_from(['"a"', '"a\\n"', "nan", "inf", "-inf", "1e308", "0", "-1", "[]", "[1, 2]", "{}",
                                '["x", "y"]', "true", "1979-05-27", '""', "[nan, 0, 0]", "[1e400, 0, 0]",
                                "[[1]]", "-0.0", "99999999999999999999"])


@st.composite
def edited(draw: st.DrawFn) -> str:
    text = TEXT
    for m in sorted(draw(st.lists(st.sampled_from(VALUES), max_size=3, unique_by=lambda m: m.start())),
                    key=lambda m: -m.start()):
        text = text[:m.start(2)] + draw(REPLACEMENTS) + text[m.end(2):]
    if draw(st.booleans()):
        text = draw(st.sampled_from(['seat = ["x"]\n', 'site = "a"\n', "room = 3\n", ""])) + text
    return text


@PROPERTY_SETTINGS
@given(edited())
def test_any_edit_is_a_named_error_or_a_finite_layout(text):
    try:
        layout = parse_layout(text, "x.toml")
    except LayoutError as exc:
        assert str(exc).startswith("x.toml: ")
        return
    assert all_finite(layout.room) and all(all_finite((s.seat, s.display)) for s in layout.sites)
    for site in layout.sites:
        assert all_finite(site.display_pose()) and all_finite(site.default_viewer_eye())
