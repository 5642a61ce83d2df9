"""The secured two-host profile (docs/security.md, "Two hosts"): mutual TLS on every link, the inter-host
router-to-router link included, and access control on both routers, derived from the topic table.

``python -m deploy.run.secure_two_host DIR --link-addr ADDR [--port P]`` (or ``remanip run --two-host --secure DIR``,
on loopback) makes, with the test CA of :mod:`deploy.run.secure` (its key apart, in ``DIR-ca/``):

- ``DIR/router_rt.pem/.key`` (``subjectAltName`` localhost, 127.0.0.1 and ADDR: the linux router checks ADDR as it
  connects), ``DIR/router_linux.pem/.key`` and ``DIR/<name>.pem/.key`` for plant, arm, base, telemetry and
  launcher, common name = the name;
- ``DIR/router_rt.json5``: listens on ``tls/127.0.0.1:P`` for plant and arm and on ``tls/ADDR:P+1`` for the linux
  router; ``DIR/router_linux.json5``: listens on ``tls/127.0.0.1:P+2`` for base, telemetry and the launcher and
  connects to ``tls/ADDR:P+1`` (the templates of ``deploy/run/zenoh/secure_two_host/``);
- ``DIR/<name>.json5``: the secured node profile (``deploy/run/zenoh/secure/node.json5``), a TLS client of its own
  host's router.

The access control of each router (:func:`access_control`) has one subject per process of its host, with the rights
of :data:`deploy.run.secure.ACCESS` (the single-host profile's table, from common.topics), and one subject for the
other host's router, whose rights are the inter-host link's (:func:`link_rights`): it may send only what the other
host's processes publish and some process of this host receives, and it receives only what this host publishes and
the other host receives (:func:`crossing`, from ``Topic.crosses_hosts``): the 1 kHz joint state and torques never
cross. Any other certificate of the CA (a node of the other host, or of this one) gets nothing from a router that is
not its own host's, and a certificate of another CA gets no link at all.

:data:`HOST_FILES` says which files each host needs: its router's and its processes' certificates and profiles and
``ca.pem``; never the CA key.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from common.errors import BusError
from common.topics import HEALTH, HOST, TABLE, TELEMETRY, hosted
from deploy.run import secure

TEMPLATES = Path(__file__).parent / "zenoh" / "secure_two_host"
HOSTS = ("rt", "linux")
ROUTERS = {"rt": "router_rt", "linux": "router_linux"}  #: each host's router (certificate common name)
#: the processes of each host that hold a certificate: the topic table's, and the launcher's observer on linux
PROCESSES = {"rt": hosted("rt"), "linux": (*hosted("linux"), secure.LAUNCHER)}
DEFAULT_PORT = secure.DEFAULT_PORT  #: [-] the rt router's local TLS port; the link is on +1, the linux router on +2
LOOPBACK = "127.0.0.1"
#: the network interfaces on which a router honours its own host's node certificates: the nodes connect over loopback,
#: so a node's key taken to the inter-host network gets nothing there (the other router's subject is not restricted:
#: its interface is the link's, whatever its name on that machine)
LOCAL_INTERFACES = ("lo",)


def other(host: str) -> str:
    """The other host of the two."""
    if host not in HOSTS:
        raise BusError(f"no host {host!r}: rt or linux")
    return HOSTS[1 - HOSTS.index(host)]


def crossing(src: str, dst: str) -> tuple[str, ...]:
    """The topics (data and health) published on host ``src`` that some process on host ``dst`` receives: what the
    inter-host link carries from ``src`` to ``dst`` (common.topics, ``Topic.crosses_hosts``)."""
    return tuple(t.key for t in (*TABLE, *HEALTH)
                 if HOST[t.publisher] == src and any(HOST[r] == dst for r in t.all_receivers))


def _tokens(name: str) -> tuple[str, ...]:
    """The liveliness tokens ``name`` holds: ``alive/<name>``, and ``ready/<name>`` but for the launcher."""
    return (f"alive/{name}",) if name == secure.LAUNCHER else (f"alive/{name}", f"ready/{name}")


def link_rights(host: str) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """What the router of ``host`` grants the other host's router: (topics it may send, topics it may receive,
    liveliness tokens it may declare)."""
    far = other(host)
    return crossing(far, host), crossing(host, far), tuple(k for n in PROCESSES[far] for k in _tokens(n))


def _keys(topics) -> list[str]:
    return [f"remanip/*/{t}" for t in topics]


def _rules(subject: str, pubs, subs, tokens) -> list[dict]:
    """The allow rules of one subject (the single-host template's shape, deploy/run/zenoh/secure/router.json5):
    publish = ingress put + egress declare_subscriber (its session must be told there are subscribers); subscribe =
    ingress declare_subscriber + egress put, never one rule for both flows (a consumer could then publish what it
    reads); its own tokens; everyone's liveliness in view."""
    out = []

    def rule(kind: str, flow: str, messages: list[str], keys) -> None:
        if keys:
            out.append({"id": f"{subject}-{kind}", "permission": "allow", "flows": [flow], "messages": messages,
                        "key_exprs": _keys(keys)})

    rule("pub", "ingress", ["put"], pubs)
    rule("matching", "egress", ["declare_subscriber"], pubs)
    rule("sub", "ingress", ["declare_subscriber"], subs)
    rule("rx", "egress", ["put"], subs)
    rule("token", "ingress", ["liveliness_token"], tokens)
    rule("alive-watch", "ingress", ["declare_liveliness_subscriber"], ("alive/*", "ready/*"))
    rule("alive-see", "egress", ["liveliness_token"], ("alive/*", "ready/*"))
    if subject in ROUTERS.values():  # a router forwards the liveliness subscribers of its side too
        rule("alive-watched", "egress", ["declare_liveliness_subscriber"], ("alive/*", "ready/*"))
    return out


def access_control(host: str) -> dict:
    """The access control of ``host``'s router: default deny; a subject per process of the host
    (:data:`deploy.run.secure.ACCESS`) and one for the other host's router (:func:`link_rights`), matched by
    certificate common name on a TLS link, the host's own processes only on :data:`LOCAL_INTERFACES`."""
    far = ROUTERS[other(host)]
    grants = {n: (*secure.ACCESS[n], _tokens(n)) for n in PROCESSES[host]} | {far: link_rights(host)}
    rules, subjects, policies = [], [], []
    for subject, (pubs, subs, tokens) in grants.items():
        mine = _rules(subject, pubs, subs, tokens)
        rules += mine
        subjects.append({"id": subject, "cert_common_names": [subject], "link_protocols": ["tls"]}
                        | ({"interfaces": list(LOCAL_INTERFACES)} if subject != far and LOCAL_INTERFACES else {}))
        policies.append({"id": subject, "subjects": [subject], "rules": [r["id"] for r in mine]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def endpoints(port: int, link_addr: str = LOOPBACK) -> dict[str, str]:
    """The layout of ``--port P``: the rt router's local endpoint on P, the inter-host link on P+1 (at the rt host's
    ``link_addr``), the linux router's local endpoint on P+2; all TLS."""
    return {"rt": f"tls/{LOOPBACK}:{port}", "link": f"tls/{link_addr}:{port + 1}",
            "linux": f"tls/{LOOPBACK}:{port + 2}"}


def render_router(host: str, certs: Path, port: int, link_addr: str = LOOPBACK) -> str:
    """The text of ``host``'s router profile for the certificates in ``certs`` (absolute paths)."""
    eps = endpoints(port, link_addr)
    text = (TEMPLATES / f"{ROUTERS[host]}.json5").read_text()
    return (text.replace("@CERTS@", json.dumps(str(Path(certs).resolve()))[1:-1])
            .replace("@LOCAL@", eps[host]).replace("@LINK@", eps["link"])
            .replace("@ACL@", _json5(access_control(host))))


def _json5(acl: dict) -> str:
    """``acl`` as JSON (valid JSON5), one rule, subject or policy a line, indented for the template."""
    parts = [f'enabled: {json.dumps(acl["enabled"])}', f'default_permission: {json.dumps(acl["default_permission"])}']
    for k in ("rules", "subjects", "policies"):
        items = "".join(f"\n      {json.dumps(x)}," for x in acl[k])
        parts.append(f"{k}: [{items}\n    ]")
    return "{\n    " + ",\n    ".join(parts) + ",\n  }"


def names(hosts: tuple[str, ...] = HOSTS) -> tuple[str, ...]:
    """Every certificate the profile needs on ``hosts``: their routers, then their processes."""
    return (*(ROUTERS[h] for h in hosts), *(n for h in hosts for n in PROCESSES[h]))


#: which files of DIR a host needs (copy these, and only these; the CA key never leaves its own directory)
HOST_FILES = {h: ("ca.pem", *(f"{n}.{ext}" for n in (ROUTERS[h], *PROCESSES[h]) for ext in ("pem", "key", "json5")))
              for h in HOSTS}


def write_profiles(out: Path, port: int, link_addr: str = LOOPBACK, hosts: tuple[str, ...] = HOSTS) -> dict[str, Path]:
    """``out/router_rt.json5``, ``out/router_linux.json5`` and ``out/<name>.json5`` for every process (a client of its
    own host's router) of ``hosts``, for the certificates in ``out``; returns ``{name: path}``."""
    eps, files = endpoints(port, link_addr), {}
    for h in hosts:
        files[ROUTERS[h]] = out / f"{ROUTERS[h]}.json5"
        files[ROUTERS[h]].write_text(render_router(h, out, port, link_addr))
        for n in PROCESSES[h]:
            files[n] = out / f"{n}.json5"
            files[n].write_text(secure.render("node", out, n, eps[h]))
    return files


def ensure(out: Path, port: int, link_addr: str = LOOPBACK, key_dir: Path | None = None,
           hosts: tuple[str, ...] = HOSTS) -> dict[str, Path]:
    """Certificates and profiles in ``out`` of ``hosts`` (default both) for the layout of :func:`endpoints`, keeping a
    CA and certificates already there (a missing one is issued by that CA, its key in ``key_dir``, default
    :func:`deploy.run.secure.ca_dir`): ``remanip run --two-host --secure DIR``; one host's directory holding only its
    own files (``hosts=("rt",)``) needs no CA key. Raises BusError when a certificate is missing and the CA key is
    not there to issue it, or when the rt router's certificate does not name ``link_addr``."""
    out = Path(out)
    sans = {n: (*secure.HOSTS, link_addr) if n == ROUTERS["rt"] else secure.HOSTS for n in names(hosts)}
    secure.issue(out, sans, key_dir)
    cert = out / f"{ROUTERS['rt']}.pem"
    if "rt" in hosts and link_addr not in secure.subject_alt_names(cert):
        raise BusError(f"{cert} does not name the inter-host address {link_addr} (it names "
                       f"{', '.join(secure.subject_alt_names(cert))}): the linux router would refuse it; issue it "
                       f"again for {link_addr} (delete it and run again with the CA key at hand)")
    return write_profiles(out, port, link_addr, hosts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.run.secure_two_host", description="Certificates and profiles "
                                 "of the secured two-host profile in DIR (docs/security.md, 'Two hosts').")
    ap.add_argument("dir", type=Path, help="where the keys, certificates and profiles go (not in the repository)")
    ap.add_argument("--link-addr", default=LOOPBACK, help="the rt host's address on the link between the hosts "
                    f"(default {LOOPBACK}: both hosts on this machine)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT,
                    help=f"the rt router's local TLS port P; the link is on P+1, the linux router on P+2 "
                    f"(default {DEFAULT_PORT})")
    ap.add_argument("--host", choices=HOSTS, default=None, help="only this host's files (DIR holds that host's "
                    "certificates only, e.g. on the host itself: writes its profiles, needs no CA key)")
    ap.add_argument("--ca-dir", type=Path, default=None,
                    help="where the CA's private key is or goes (default: DIR-ca beside DIR; never inside DIR)")
    a = ap.parse_args(argv)
    if not 0 < a.port < 65534:
        print(f"error: --port {a.port}: wants 1..65533 (the layout takes P, P+1 and P+2)", file=sys.stderr)
        return 2
    key_dir = a.ca_dir if a.ca_dir is not None else secure.ca_dir(a.dir)
    if a.dir.exists() and key_dir.resolve() == a.dir.resolve():
        print(f"error: --ca-dir must not be DIR itself ({a.dir}): a host gets DIR, never the CA key", file=sys.stderr)
        return 2
    hosts = HOSTS if a.host is None else (a.host,)
    try:
        files = ensure(a.dir, a.port, a.link_addr, key_dir, hosts)
    except BusError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    eps = endpoints(a.port, a.link_addr)
    print(f"certificates and profiles in {a.dir.resolve()}; the CA key, if one was needed, in {key_dir.resolve()} "
          "(keep it off both hosts). Copy to each host only its files:")
    for h in hosts:
        print(f"  {h} host: {' '.join(HOST_FILES[h])}")
    wait = "--wait-for plant,arm,base,telemetry"
    if "rt" in hosts:
        print(f"on the rt host (router on {eps['rt']} and {eps['link']}):")
        print(f"  remanip router --profile {files['router_rt']}")
        print(f"  remanip plant --scenario paper --zenoh {files['plant']} {wait}")
        print(f"  remanip arm   --scenario paper --zenoh {files['arm']} {wait} --rt")
    if "linux" in hosts:
        print(f"on the linux host (router on {eps['linux']}, connecting to {eps['link']}):")
        print(f"  remanip router --profile {files['router_linux']}")
        print(f"  remanip base  --scenario paper --zenoh {files['base']} {wait}")
        print(f"  remanip telemetry --scenario paper --zenoh {files[TELEMETRY]} --save run.rrd")
    print("(the profiles name the files by their absolute paths here: copy DIR to the same path on each host, or edit "
          "the paths)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
