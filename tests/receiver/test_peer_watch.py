import logging

from gazelink.receiver.peer_watch import PeerWatch

S = 1_000_000_000


def test_a_quiet_peer_is_named_once_with_its_address_and_when_back(caplog):
    watch = PeerWatch(["b", "c"], {"b": "tcp://10.231.0.2:5561"}, start_ns=0)
    with caplog.at_level(logging.INFO, "gazelink.receive"):
        assert watch.check(1 * S, {"b": S}) == []
        assert watch.check(int(3.5 * S), {"b": S}) == ["c"]  # never heard: 3 s after start
        assert watch.check(4 * S + 1, {"b": S}) == ["b"]
        assert watch.check(9 * S, {"b": S}) == []  # still quiet: no second warning
        watch.check(10 * S, {"b": 10 * S, "c": 10 * S})
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0].startswith("nothing from site c at (through the hub) in 3 s")
    assert lines[1] == "nothing from site b at tcp://10.231.0.2:5561 for 3 s"
    assert sum("is back" in m for m in lines) == 2 and watch.warnings == 2
