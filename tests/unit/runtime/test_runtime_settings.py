"""Session settings: flags -> settings -> Zenoh config paths (no network)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from protocol.codec import MAX_PAYLOAD_BYTES
from services.runtime import SessionSettings, add_session_args, settings_from_args, zenoh_config


def parse(*argv: str, base: SessionSettings | None = None) -> SessionSettings:
    p = argparse.ArgumentParser()
    add_session_args(p)
    return settings_from_args(p.parse_args(list(argv)), base=base)


def test_defaults_are_loopback_peer_without_multicast() -> None:
    s = parse()
    assert s.mode == "peer"
    assert s.connect == ("tcp/127.0.0.1:7447",)
    assert s.listen == ("tcp/127.0.0.1:0",)
    pairs = dict(s.zenoh_pairs())
    assert pairs["scouting/multicast/enabled"] is False
    assert pairs["mode"] == "peer"


def test_flags_override_and_endpoint_lists() -> None:
    s = parse(
        "--mode",
        "client",
        "--connect",
        "tcp/10.0.0.1:7447,tcp/10.0.0.2:7447",
        "--listen",
        "none",
        "--root",
        "lab2",
    )
    assert s.mode == "client"
    assert s.connect == ("tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447")
    assert s.listen == ()
    assert s.keys.alive("x", 1) == "lab2/v1/alive/x/1"
    # An empty list, not left out: left out, Zenoh's default would listen on every interface.
    assert dict(s.zenoh_pairs())["listen/endpoints"] == []


def test_a_client_listens_nowhere_unless_asked() -> None:
    assert parse("--mode", "client").listen == ()
    assert SessionSettings(mode="client").listen == ()
    assert parse("--mode", "client", "--listen", "tcp/127.0.0.1:0").listen == ("tcp/127.0.0.1:0",)
    assert parse("--mode", "peer", "--listen", "none").listen == ()
    assert parse().listen == ("tcp/127.0.0.1:0",)  # a peer: loopback only


def test_every_session_caps_messages_at_the_codec_limit() -> None:
    for s in (parse(), parse("--mode", "client"), SessionSettings(mode="router")):
        pairs = dict(s.zenoh_pairs())
        assert pairs["transport/link/rx/max_message_size"] == MAX_PAYLOAD_BYTES + 64 * 1024
        assert pairs["transport/link/tx/batch_size"] == pairs["transport/link/rx/buffer_size"]
        zenoh_config(s)  # Zenoh accepts them


def test_base_values_survive_when_flags_are_absent() -> None:
    base = SessionSettings(mode="router", listen=("tcp/127.0.0.1:7447",), connect=())
    s = parse("--lease-ms", "2000", base=base)
    assert (s.mode, s.listen, s.connect, s.lease_ms) == (
        "router",
        ("tcp/127.0.0.1:7447",),
        (),
        2000,
    )


def test_security_sections_pass_through_to_zenoh_paths(tmp_path: Path) -> None:
    pw = tmp_path / "pw"
    pw.write_text("s3cret\n")
    acl = tmp_path / "acl.json"
    acl.write_text(
        json.dumps(
            {
                "enabled": True,
                "default_permission": "deny",
                "rules": [],
                "subjects": [],
                "policies": [],
            }
        )
    )
    s = parse(
        "--tls-ca",
        "ca.pem",
        "--tls-cert",
        "me.pem",
        "--tls-key",
        "me.key",
        "--tls-mtls",
        "--user",
        "robot",
        "--password-file",
        str(pw),
        "--access-control",
        str(acl),
        "--zenoh",
        "transport/link/tx/lease=1500",
        "--zenoh",
        "adminspace/enabled=true",
    )
    pairs = dict(s.zenoh_pairs())
    assert pairs["transport/link/tls/root_ca_certificate"] == "ca.pem"
    assert (
        pairs["transport/link/tls/listen_certificate"]
        == pairs["transport/link/tls/connect_certificate"]
        == "me.pem"
    )
    assert pairs["transport/link/tls/enable_mtls"] is True
    assert pairs["transport/auth/usrpwd/user"] == "robot"
    assert pairs["transport/auth/usrpwd/password"] == "s3cret"
    assert pairs["access_control"]["default_permission"] == "deny"
    assert pairs["transport/link/tx/lease"] == 1500
    assert pairs["adminspace/enabled"] is True
    assert "s3cret" not in s.zenoh_json()
    zenoh_config(s)  # Zenoh itself accepts every path


def test_config_file_is_the_base(tmp_path: Path) -> None:
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", transport: { link: { tx: { lease: 3000 } } } }')
    cfg = zenoh_config(parse("--zenoh-config", str(f)))
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 3000
    assert json.loads(cfg.get_json("mode")) == "peer"  # the named fields come after the file


def test_the_old_config_flag_says_where_it_went(capsys: pytest.CaptureFixture[str]) -> None:
    """``--config`` is the experiments' TOML everywhere; a session refuses it by name."""
    with pytest.raises(SystemExit):
        parse("--config", "z.json5")
    assert "a Zenoh JSON5 config file is --zenoh-config FILE" in capsys.readouterr().err


def test_bad_values_are_refused_with_reasons() -> None:
    with pytest.raises(Exception, match="not a valid key chunk"):
        parse("--id", "a/b")
    with pytest.raises(Exception, match="bad_root"):
        parse("--root", "a*")
    with pytest.raises(SystemExit):
        parse("--zenoh", "no-equals-sign")
    with pytest.raises(ValueError, match="rejected"):
        zenoh_config(parse("--zenoh", "no/such/path=1"))
