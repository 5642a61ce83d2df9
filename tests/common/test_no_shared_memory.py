"""No remanip process uses Zenoh's shared memory (common/zenoh_config.py, "No shared memory"; issue 20): on a link
between two processes of one host Zenoh's default puts a payload of 3072 bytes or more there, and its receive path
drops such a message silently when the buffer is no longer valid as it is mapped. The scan (3.3 kB) is the only
message that large, and the only one late joiners still lost (docs/reliability.md, "A late joiner got nothing")."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import zenoh

from common.zenoh_config import LOOPBACK, free_port, tcp, zenoh_config
from deploy.run.process import resolve_profile

SCAN_BYTES = 3300  #: a scan's payload (docs/messages.md: 3.3 kB, 360 rays)


def profiles(tmp_path: Path) -> dict[str, zenoh.Config]:
    """Every profile a process of the system opens its session with: the built-in mesh profile and every file, the
    secured templates rendered as ``remanip run --secure`` does."""
    from deploy.run import secure, secure_two_host

    out = {"built-in mesh": zenoh_config(None)}
    for name in ("peer", "two_host/node", "two_host/router_rt", "two_host/router_linux"):
        out[name] = zenoh_config(resolve_profile(name))
    for name in ("router", "node"):
        f = tmp_path / f"secure_{name}.json5"
        f.write_text(secure.render(secure.TEMPLATES / f"{name}.json5", tmp_path, node="plant"))
        out[f"secure/{name}"] = zenoh_config(f)
    for host in secure_two_host.ROUTERS:
        f = tmp_path / f"secure_two_host_{host}.json5"
        f.write_text(secure_two_host.render_router(host, tmp_path, 7446))
        out[f"secure_two_host/{secure_two_host.ROUTERS[host]}"] = zenoh_config(f)
    return out


def test_no_profile_enables_shared_memory(tmp_path):
    cfgs = profiles(tmp_path)
    assert len(cfgs) == 9
    for name, cfg in cfgs.items():
        assert json.loads(cfg.get_json("transport/shared_memory/enabled")) is False, name


def _received_in_shm(overrides: dict) -> int:
    """Two mesh-profile peers (``overrides`` on both) on loopback: how many of 100 scan-sized puts, 20 ms apart,
    arrived in shared memory (Zenoh makes its pool lazily, so the first ones never do)."""
    port = free_port()
    got: list[bool] = []

    def on_sample(sample: zenoh.Sample) -> None:
        got.append(sample.payload.as_shm() is not None)

    sub_cfg = zenoh_config(None, listen=[tcp(LOOPBACK, port)], connect=[], overrides=overrides)
    pub_cfg = zenoh_config(None, listen=[], connect=[tcp(LOOPBACK, port)], overrides=overrides)
    with zenoh.open(sub_cfg) as sub_s, zenoh.open(pub_cfg) as pub_s:
        sub_s.declare_subscriber("test/shm/scan", on_sample)
        pub = pub_s.declare_publisher("test/shm/scan")
        for _ in range(100):
            pub.put(bytes(SCAN_BYTES))
            time.sleep(0.02)
        time.sleep(0.2)
    assert len(got) >= 50, f"only {len(got)} of 100 arrived"
    return sum(got)


@pytest.mark.integration
def test_a_scan_sized_message_does_not_travel_in_shared_memory():
    assert _received_in_shm({}) == 0
    # the same with Zenoh's default (shared memory on): most do, so the check above can fail
    assert _received_in_shm({"transport/shared_memory/enabled": True}) >= 50
