"""Property tests of the calibration profile reader: any edit of a saved profile is a
ProfileError naming the file, or a profile whose corrections are finite."""

from __future__ import annotations

import re

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from gazelink.protocol.layout import load_layout
from gazelink.sender.calibration import Profile, ProfileError, identity, parse_profile, profile_to_text
from tests.support.fuzz import PROPERTY_SETTINGS, all_finite

D = load_layout().site("a").display
TEXT = profile_to_text(Profile("ann", identity(), D.width, D.height, D.distance))
VALUES = list(re.finditer(r"(?m)^(\s*[A-Za-z_]+\s*=\s*)(.+)$", TEXT))
REPLACEMENTS = st.sampled_from(['"a"', "nan", "inf", "-inf", "1e308", "0", "-1", "[]", "[1, 2]", "{}", "true",
                                '""', "[nan]", "[[1e400]]", "99999999999999999999", '"\\u0000"', "2", "3"])


@st.composite
def edited(draw: st.DrawFn) -> str:
    text = TEXT
    for m in sorted(draw(st.lists(st.sampled_from(VALUES), max_size=3, unique_by=lambda m: m.start())),
                    key=lambda m: -m.start()):
        text = text[:m.start(2)] + draw(REPLACEMENTS) + text[m.end(2):]
    return text


@PROPERTY_SETTINGS
@given(edited())
def test_any_edit_is_a_named_error_or_a_finite_profile(text):
    try:
        profile = parse_profile(text, "p.toml")
    except ProfileError as exc:
        assert "p.toml" in str(exc)
        return
    assert all_finite(profile)
    out = profile.apply_at(np.array([[0.1, -0.05]]), D.distance, 0.0)
    assert np.all(np.isfinite(out))
