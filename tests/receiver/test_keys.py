"""The window's key map (receiver.keys): pure, what the window, the loop and --help read."""

from gazelink.receiver.keys import KEYS, Action, action_for, help_text, hint, keys_of


def test_each_key_maps_to_its_action():
    assert action_for("escape") is action_for("q") is Action.QUIT
    assert action_for("f11") is action_for("f") is Action.FULLSCREEN
    assert action_for("c") is Action.CALIBRATE
    assert action_for("s") is Action.STEREO
    assert action_for("o") is Action.OVERLAY
    # a study's rating keys and space are not the session's
    assert all(action_for(k) is None for k in [*"0123456789", " ", "x", "Q", ""])


def test_every_action_has_a_key_and_the_help_and_hint_name_them_all():
    assert {a for a in KEYS.values()} == set(Action)
    assert keys_of(Action.QUIT) == ["Esc", "q"] and keys_of(Action.FULLSCREEN) == ["F11", "f"]
    lines = help_text().splitlines()
    assert lines == ["  Esc/q    quit", "  F11/f    full screen", "  c        calibrate", "  s        stereo mode",
                     "  o        status overlay"]
    assert hint() == "q quit, f full screen, c calibrate, s stereo mode, o status overlay"
    assert hint().isascii()  # the overlay's font draws ASCII only
    assert "calibrate" not in help_text([Action.QUIT, Action.STEREO])
