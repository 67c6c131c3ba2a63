"""Keys like SSH: made on first use, owner-only, trusted by invitation, revocable."""

import stat

import pytest

from gazelink.commands.keys import main as keys_main
from gazelink.keys import Invitation, KeysError, KeyStore, TrustedPeer
from gazelink.security import is_loopback, site_security


def test_key_pair_is_made_once_owner_only_and_kept(tmp_path):
    store = KeyStore(tmp_path / "cfg")
    first = store.keys()
    assert stat.S_IMODE(store.key_path.stat().st_mode) == 0o600
    assert stat.S_IMODE(store.directory.stat().st_mode) == 0o700
    assert KeyStore(tmp_path / "cfg").keys() == first


def test_a_key_file_others_can_read_is_refused(tmp_path):
    store = KeyStore(tmp_path)
    store.keys()
    store.key_path.chmod(0o644)
    with pytest.raises(KeysError, match="readable by others"):
        store.keys()


def test_invitation_round_trip_and_damage_is_named(tmp_path):
    inv = KeyStore(tmp_path).invitation("a", "tcp://10.231.0.1:5551")
    text = str(inv)
    assert Invitation.parse(text) == inv
    with pytest.raises(KeysError, match="check digits"):
        Invitation.parse(text[:30] + ("x" if text[30] != "x" else "y") + text[31:])
    with pytest.raises(KeysError, match="cut short"):
        Invitation.parse(text.rsplit(",", 1)[0])
    with pytest.raises(KeysError, match="not a gazelink invitation"):
        Invitation.parse("ssh-ed25519 AAAA")


def test_trust_list_revoke_through_the_command(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert keys_main(["--config-dir", str(a), "invite", "--site", "a", "--address", "tcp://10.231.0.1:5551"]) == 0
    invitation = capsys.readouterr().out.strip()
    assert keys_main(["--config-dir", str(b), "trust", invitation]) == 0
    assert "now trusted" in capsys.readouterr().out
    assert keys_main(["--config-dir", str(b), "trust", invitation]) == 0
    assert "already trusted" in capsys.readouterr().out
    peers = KeyStore(b).peers()
    assert peers["a"].public == KeyStore(a).keys().public and peers["a"].address == "tcp://10.231.0.1:5551"
    assert stat.S_IMODE(KeyStore(b).peers_path.stat().st_mode) == 0o600
    keys_main(["--config-dir", str(b), "list"])
    assert capsys.readouterr().out.startswith("a ")
    assert keys_main(["--config-dir", str(b), "revoke", "a"]) == 0
    assert KeyStore(b).peers() == {}
    assert keys_main(["--config-dir", str(b), "revoke", "a"]) == 2
    assert "is not trusted" in capsys.readouterr().err


def test_a_changed_key_for_a_trusted_site_needs_replace(tmp_path, capsys):
    store = KeyStore(tmp_path / "b")
    store.trust(TrustedPeer("a", KeyStore(tmp_path / "a1").keys().public))
    impostor = KeyStore(tmp_path / "a2").invitation("a", "tcp://10.0.0.9:5551")
    assert keys_main(["--config-dir", str(tmp_path / "b"), "trust", str(impostor)]) == 2
    assert "already trusted with another key" in capsys.readouterr().err
    assert keys_main(["--config-dir", str(tmp_path / "b"), "trust", str(impostor), "--replace"]) == 0


def test_own_invitation_is_not_trusted(tmp_path, capsys):
    inv = KeyStore(tmp_path).invitation("a", "tcp://10.0.0.1:5551")
    assert keys_main(["--config-dir", str(tmp_path), "trust", str(inv)]) == 2
    assert "own" in capsys.readouterr().err


def test_config_dir_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("GAZELINK_CONFIG_DIR", str(tmp_path / "env"))
    assert KeyStore().directory == tmp_path / "env"
    monkeypatch.delenv("GAZELINK_CONFIG_DIR")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    assert KeyStore().directory == tmp_path / "xdg" / "gazelink"


@pytest.mark.parametrize("endpoint,local", [("tcp://127.0.0.1:5551", True), ("tcp://localhost:1", True),
                                            ("tcp://[::1]:5", True), ("ipc:///tmp/x", True),
                                            ("tcp://*:5551", False), ("tcp://10.231.0.1:5551", False),
                                            ("tcp://site-b:5551", False)])
def test_loopback(endpoint, local):
    assert is_loopback(endpoint) is local


def test_security_is_plaintext_on_loopback_and_curve_beyond(tmp_path):
    assert not site_security(tmp_path, "a", ["tcp://127.0.0.1:5551"]).curve
    with pytest.raises(KeysError, match="trusts no one yet"):
        site_security(tmp_path, "a", ["tcp://*:5551"])
    assert not site_security(tmp_path, "a", ["tcp://*:5551"], insecure=True).curve
    KeyStore(tmp_path).trust(TrustedPeer("b", KeyStore(tmp_path / "b").keys().public, "tcp://10.231.0.2:5561"))
    sec = site_security(tmp_path, "a", ["tcp://*:5551"])
    assert sec.curve and sec.peer("tcp://10.231.0.2:5561", "b").server_key == KeyStore(tmp_path / "b").keys().public
    assert sec.peer("tcp://10.231.0.2:5999").server_key == KeyStore(tmp_path / "b").keys().public  # same host
    with pytest.raises(KeysError, match="'c' at"):
        sec.peer("tcp://10.231.0.3:5551", "c")
    with pytest.raises(KeysError, match="no trusted key for"):
        sec.peer("tcp://10.231.0.3:5551")


def test_insecure_warns_once_naming_the_endpoints(tmp_path, monkeypatch, caplog):
    import gazelink.security

    monkeypatch.setattr(gazelink.security, "_warned_insecure", False)
    with caplog.at_level("WARNING", "gazelink.security"):
        site_security(tmp_path, "a", ["tcp://*:5551", "tcp://127.0.0.1:5552"], insecure=True)
        site_security(tmp_path, "a", ["tcp://*:5551"], insecure=True)
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 1 and warnings[0].startswith("--insecure: plaintext on tcp://*:5551;")
    assert not (tmp_path / "site.key").exists()  # plaintext makes no key
