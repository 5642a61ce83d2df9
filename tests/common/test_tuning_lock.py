"""The tuning lock (issue 18): on a secured session, REMANIP_TUNING's zenoh overrides may set timings and
buffers only; mode, endpoints, TLS and access-control keys are refused with a clear error."""

from __future__ import annotations

import pytest

from common.errors import BusError
from common.zenoh_config import check_overrides, is_secured, zenoh_config
from deploy.run import secure
from deploy.run.process import TUNING_ENV, BusOptions

FORBIDDEN = [
    {"mode": "peer"},
    {"listen/endpoints": ["tcp/127.0.0.1:7999"]},
    {"connect/endpoints": ["tcp/127.0.0.1:7999"]},
    {"transport/link/tls/root_ca_certificate": "/tmp/other-ca.pem"},
    {"access_control/enabled": False},
    {"scouting/multicast/enabled": True},
    {"transport/link/tx/lease": 5000, "mode": "peer"},  # one bad key spoils the map
]


@pytest.fixture
def secured_profiles(tmp_path):
    """The shipped secure templates rendered for a directory (no certificate needs to exist to parse them)."""
    node = tmp_path / "arm.json5"
    node.write_text(secure.render("node", tmp_path, node="arm"))
    router = tmp_path / "router.json5"
    router.write_text(secure.render("router", tmp_path))
    return node, router


def test_shipped_secure_profiles_are_secured_and_the_default_is_not(secured_profiles):
    node, router = secured_profiles
    assert is_secured(zenoh_config(node)) and is_secured(zenoh_config(router))
    assert not is_secured(zenoh_config(None))


@pytest.mark.parametrize("overrides", FORBIDDEN, ids=lambda o: ",".join(o))
def test_secured_session_refuses_keys_that_open_a_way_round_the_acl(secured_profiles, overrides):
    for profile in secured_profiles:
        with pytest.raises(BusError, match="secured session: tuning may not set"):
            zenoh_config(profile, overrides=overrides)


def test_secured_session_takes_timings_and_buffers(secured_profiles):
    node, _ = secured_profiles
    cfg = zenoh_config(node, overrides={"transport/link/tx/lease": 5000, "transport/link/rx/buffer_size": 65535,
                                        "transport/unicast/open_timeout": 2000})
    assert cfg.get_json("transport/link/tx/lease") == "5000"


def test_open_profile_keeps_every_override():
    cfg = zenoh_config(None, overrides={"mode": "client", "transport/link/tx/lease": 5000})
    assert cfg.get_json("mode") == '"client"'
    check_overrides({"mode": "peer"}, secured=False)  # no error off the secured profile


def test_the_environment_cannot_switch_a_secured_node_to_peer(secured_profiles, monkeypatch):
    """The path a node takes: REMANIP_TUNING -> BusOptions.open -> the session is never opened."""
    node, _ = secured_profiles
    monkeypatch.setenv(TUNING_ENV, '{"zenoh": {"mode": "peer"}}')
    with pytest.raises(BusError, match="mode"):
        BusOptions(profile=str(node)).open(clock=None, node="arm")
