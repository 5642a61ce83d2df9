"""The secured two-host profile (deploy/run/secure_two_host.py, deploy/run/zenoh/secure_two_host/; issue 18).

Unit: each router's access control, read the way Zenoh reads it, grants its own host's processes exactly their rights
of the topic table (``deploy.run.secure.ACCESS``), the other host's router exactly what must cross the inter-host link
(the topic table's cross-host rows, spelt out below as well), and nothing to anyone else; the rendered profiles are
TLS only with the ``--port P`` layout (P, P+1, P+2); a host's files never include the CA key.

The network-namespace test of the profile (rogues on the inter-host link) is tests/deploy/run/test_secure_netns.py.
"""

from __future__ import annotations

import json
import stat

import pytest
import zenoh

from common.errors import BusError
from common.topics import HEALTH, HOST, TABLE, hosted
from deploy.run import secure_two_host as s2
from deploy.run.secure import ACCESS, LAUNCHER, allows, ca_dir, listed

ROBOT = "xr4000"
TOPICS = [t.key for t in (*TABLE, *HEALTH)]
#: what the inter-host link carries, written out: the 1 kHz joint state and torques stay on the rt host
RT_TO_LINUX = {"plant/odom", "plant/scan", "arm/gripper_ref", "plant/truth", "plant/health", "arm/health"}
LINUX_TO_RT = {"base/cmd_vel", "base/pose_est"}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Certificates and profiles for --port 21000 with the rt host at 10.42.0.1 on the link; (dir, files, acls)."""
    out = tmp_path_factory.mktemp("two") / "certs"
    files = s2.ensure(out, 21000, "10.42.0.1")
    acls = {h: json.loads(zenoh.Config.from_file(str(files[s2.ROUTERS[h]])).get_json("access_control"))
            for h in s2.HOSTS}
    return out, files, acls


def test_the_link_carries_exactly_the_cross_host_rows_of_the_topic_table():
    for src, dst in (("rt", "linux"), ("linux", "rt")):
        want = {t.key for t in (*TABLE, *HEALTH) if HOST[t.publisher] == src and t.crosses_hosts}
        assert set(s2.crossing(src, dst)) == want
    assert set(s2.crossing("rt", "linux")) == RT_TO_LINUX
    assert set(s2.crossing("linux", "rt")) == LINUX_TO_RT


def test_each_router_grants_the_other_router_only_the_link(made):
    _, _, acls = made
    for host, far, sent, received in (("rt", "router_linux", LINUX_TO_RT, RT_TO_LINUX),
                                      ("linux", "router_rt", RT_TO_LINUX, LINUX_TO_RT)):
        acl = acls[host]
        assert acl["enabled"] and acl["default_permission"] == "deny"
        for topic in TOPICS:
            key = f"remanip/{ROBOT}/{topic}"
            assert allows(acl, far, "put", "ingress", key) == (topic in sent), (host, far, "send", topic)
            assert allows(acl, far, "declare_subscriber", "egress", key) == (topic in sent), (host, "matching", topic)
            assert allows(acl, far, "declare_subscriber", "ingress", key) == (topic in received), (host, topic)
            assert allows(acl, far, "put", "egress", key) == (topic in received), (host, far, "receive", topic)
        for topic in ("plant/joint_state", "arm/joint_torque"):  # the 1 kHz loop never crosses
            assert not allows(acl, far, "put", "egress", f"remanip/{ROBOT}/{topic}")
            assert not allows(acl, far, "put", "ingress", f"remanip/{ROBOT}/{topic}")
        far_procs = [*hosted(s2.other(host)), *([LAUNCHER] if host == "rt" else [])]
        for n in (*hosted("rt"), *hosted("linux"), LAUNCHER):  # tokens: the far host's processes only
            assert allows(acl, far, "liveliness_token", "ingress", f"remanip/{ROBOT}/alive/{n}") == (n in far_procs)
        assert allows(acl, far, "liveliness_token", "egress", f"remanip/{ROBOT}/alive/plant")


def test_each_router_grants_its_own_processes_their_table_rights_and_no_one_else_anything(made):
    _, _, acls = made
    for host in s2.HOSTS:
        acl = acls[host]
        mine = s2.PROCESSES[host]
        assert set(mine) == {*hosted(host), *([LAUNCHER] if host == "linux" else [])}
        for cn in mine:
            pubs, subs = ACCESS[cn]
            for topic in TOPICS:
                key = f"remanip/{ROBOT}/{topic}"
                may_pub, may_sub = listed(pubs, topic, ROBOT), listed(subs, topic, ROBOT)
                assert allows(acl, cn, "put", "ingress", key) == may_pub, (host, cn, "publish", topic)
                assert allows(acl, cn, "declare_subscriber", "egress", key) == may_pub, (host, cn, topic)
                assert allows(acl, cn, "declare_subscriber", "ingress", key) == may_sub, (host, cn, topic)
                assert allows(acl, cn, "put", "egress", key) == may_sub, (host, cn, "receive", topic)
            for other in (*hosted("rt"), *hosted("linux")):
                assert allows(acl, cn, "liveliness_token", "ingress", f"remanip/{ROBOT}/alive/{other}") == (
                    other == cn)
        strangers = [n for n in (*hosted("rt"), *hosted("linux"), LAUNCHER) if n not in mine]
        strangers += [s2.ROUTERS[host], "router", "intruder", ""]  # its own name, the single-host router, anyone
        for cn in strangers:  # e.g. the telemetry bridge's certificate used on the rt router: nothing at all
            assert not any(allows(acl, cn, m, f, f"remanip/{ROBOT}/{t}") for m in ("put", "declare_subscriber")
                           for f in ("ingress", "egress") for t in TOPICS), (host, cn)
            assert not allows(acl, cn, "liveliness_token", "ingress", f"remanip/{ROBOT}/alive/{cn or 'x'}")
    for host in s2.HOSTS:  # a node certificate counts only on its host's loopback; the other router's on any link
        far = s2.ROUTERS[s2.other(host)]
        for sub in acls[host]["subjects"]:
            assert sub.get("interfaces") == (None if sub["id"] == far else ["lo"]), (host, sub)
    assert not allows(acls["rt"], "telemetry", "put", "ingress", f"remanip/{ROBOT}/base/cmd_vel")
    assert not allows(acls["rt"], "router_linux", "put", "ingress", f"remanip/{ROBOT}/arm/joint_torque")


def test_profiles_are_tls_only_in_the_port_layout(made):
    out, files, _ = made
    cfg = {n: zenoh.Config.from_file(str(p)) for n, p in files.items()}

    def eps(name: str, side: str) -> list[str]:
        return json.loads(cfg[name].get_json(f"{side}/endpoints"))

    assert eps("router_rt", "listen") == ["tls/127.0.0.1:21000", "tls/10.42.0.1:21001"]
    assert eps("router_rt", "connect") == []
    assert eps("router_linux", "listen") == ["tls/127.0.0.1:21002"]
    assert eps("router_linux", "connect") == ["tls/10.42.0.1:21001"]
    for n in s2.PROCESSES["rt"]:
        assert eps(n, "connect") == ["tls/127.0.0.1:21000"] and eps(n, "listen") == []
    for n in s2.PROCESSES["linux"]:
        assert eps(n, "connect") == ["tls/127.0.0.1:21002"] and eps(n, "listen") == []
    for n, c in cfg.items():
        tls = json.loads(c.get_json("transport/link/tls"))
        assert tls["enable_mtls"] is True and tls["root_ca_certificate"] == str(out.resolve() / "ca.pem"), n
        assert json.loads(c.get_json("scouting/gossip/enabled")) is False, n
        assert json.loads(c.get_json("mode")) == ("router" if n.startswith("router") else "client"), n
    lx = json.loads(cfg["router_linux"].get_json("transport/link/tls"))  # it presents its own certificate as it
    assert lx["connect_certificate"] == lx["listen_certificate"] == str(out.resolve() / "router_linux.pem")  # connects
    from deploy.run.secure import subject_alt_names

    assert "10.42.0.1" in subject_alt_names(out / "router_rt.pem")  # what the linux router checks on the link


def test_a_host_gets_its_files_and_the_ca_certificate_never_the_ca_key(made):
    out, _, _ = made
    assert not (out / "ca.key").exists() and (ca_dir(out) / "ca.key").exists()
    for host, files in s2.HOST_FILES.items():
        assert "ca.pem" in files and not any(f.startswith("ca.") and f != "ca.pem" for f in files)
        assert all((out / f).is_file() for f in files), host
        keys = {f[:-4] for f in files if f.endswith(".key")}
        assert keys == {s2.ROUTERS[host], *s2.PROCESSES[host]}, host
        for f in files:
            if f.endswith(".key"):
                assert stat.S_IMODE((out / f).stat().st_mode) == 0o600


def test_a_router_certificate_without_the_link_address_is_a_clear_error(tmp_path):
    s2.ensure(tmp_path / "c", 21000)  # loopback: the rt router's certificate names 127.0.0.1
    with pytest.raises(BusError, match="does not name the inter-host address 10.9.8.7"):
        s2.ensure(tmp_path / "c", 21000, "10.9.8.7")


def test_the_tool_refuses_a_port_whose_layout_does_not_fit(tmp_path, capsys):
    assert s2.main([str(tmp_path / "c"), "--port", "65534"]) == 2
    assert "P+2" in capsys.readouterr().err
    assert s2.main([str(tmp_path / "c"), "--port", "21000", "--link-addr", "10.42.0.1"]) == 0
    out = capsys.readouterr().out
    assert "tls/10.42.0.1:21001" in out and "ca.key" not in out


def test_a_host_with_only_its_own_files_gets_its_profiles_without_the_ca_key(made, tmp_path):
    import shutil

    out, _, _ = made
    rt = tmp_path / "rt"
    rt.mkdir()
    for f in s2.HOST_FILES["rt"]:
        if not f.endswith(".json5"):
            shutil.copy(out / f, rt / f)
    assert s2.main([str(rt), "--host", "rt", "--link-addr", "10.42.0.1", "--port", "21000"]) == 0
    assert sorted(p.name for p in rt.glob("*.json5")) == ["arm.json5", "plant.json5", "router_rt.json5"]
    assert not ca_dir(rt).exists()  # nothing was issued, no CA was made
    (rt / "arm.pem").unlink()  # a missing certificate with no CA key at hand: a clear error
    assert s2.main([str(rt), "--host", "rt", "--link-addr", "10.42.0.1"]) == 2


def test_run_refuses_a_port_whose_layout_does_not_fit(tmp_path):
    from typer.testing import CliRunner

    from deploy.cli import app
    from deploy.run.topology import SPAN

    res = CliRunner().invoke(app, ["run", "--scenario", "line", "--two-host", "--secure", str(tmp_path / "c"),
                                   "--port", "65534"])
    limit = f"1..{65536 - SPAN['secure_two_host']}"  # its three ports and the gateway's public endpoint
    assert res.exit_code == 2 and "--port 65534" in res.output and limit in res.output, res.output
    assert not (tmp_path / "c").exists()  # refused before anything was made


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_remanip_run_two_host_secure_runs_the_system_through_both_routers(tmp_path):
    """`remanip run --two-host --secure DIR`: certificates made in DIR, both routers, the nodes, the recording bridge
    and the launcher (subject launcher, linux host) on mutual TLS; the arm's path advances in the recording, which
    means the gripper reference crossed to the linux host and the base's commands came back."""
    import subprocess
    import sys

    from deploy.telemetry.recording import read_scalars

    cli = [sys.executable, "-c", "from deploy.cli import app; app(prog_name='remanip')"]
    certs, rec = tmp_path / "certs", tmp_path / "run"
    res = subprocess.run([*cli, "run", "--two-host", "--secure", str(certs), "--scenario", "line", "--duration", "12",
                          "--no-rt", "--record", str(rec), "--status-every", "3"], capture_output=True, text=True,
                         timeout=200)
    out = res.stdout + res.stderr
    assert res.returncode == 1, out  # 1: not completed within the 12 s asked for (the path takes longer)
    assert "two hosts on loopback, secured" in out and "all alive" in out
    assert not (certs / "ca.key").exists() and (ca_dir(certs) / "ca.key").exists()
    assert {f"{n}.pem" for n in s2.names()} <= {p.name for p in certs.iterdir()}
    t, s_ = read_scalars(rec / "telemetry.rrd", "metrics/s")
    assert len(t) > 100 and s_[-1, 0] > s_[0, 0] + 0.05, "the path did not advance on the secured two-host profile"
    _, v = read_scalars(rec / "telemetry.rrd", "metrics/base_speed")
    assert v[:, 0].max() > 0.02, "the base never moved: its commands did not cross the link to the plant"
    summary = json.loads((rec / "summary.json").read_text())
    assert summary["completed"] is False and summary["clearance_min"] > 0.3
