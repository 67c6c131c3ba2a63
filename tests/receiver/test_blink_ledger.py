"""The blink ledger's rules, one by one (receiver/blink_ledger.py, docs/protocol.md)."""

from gazelink.receiver import blink_ledger as bl
from gazelink.receiver.blink_ledger import BlinkLedger

MS = 1_000_000


def test_an_event_before_its_gaze_sample_is_not_awaited_again():
    led, new = bl.on_event(bl.on_gaze_count(BlinkLedger(), 3, 0), 4, 5 * MS)
    led = bl.on_gaze_count(led, 4, 10 * MS)
    assert new and led.awaiting == () and bl.expire(led, 5_000 * MS).missed == 0


def test_a_lone_backwards_count_is_ignored_and_a_confirmed_one_adopted():
    led = bl.on_gaze_count(BlinkLedger(), 40, 0)
    led = bl.on_gaze_count(led, 7, 1 * MS)  # one odd sample
    led = bl.on_gaze_count(led, 41, 2 * MS)  # the stream carries on from 40
    assert led.count == 41 and led.discontinuities == 0
    led = bl.on_gaze_count(led, 0, 3 * MS)
    led = bl.on_gaze_count(led, 1, 4 * MS)  # continues from 0: a restart
    assert led.count == 1 and led.discontinuities == 1 and led.awaiting == ()


def test_what_the_ledger_remembers_is_bounded():
    led = BlinkLedger()
    for k in range(10_000):
        led, _ = bl.on_event(led, k, 0)
        led = bl.on_gaze_count(led, (k * bl.MAX_STEP) % 2**32, 0)
    assert len(led.seen) <= bl.MAX_REMEMBERED and len(led.awaiting) <= bl.MAX_REMEMBERED
