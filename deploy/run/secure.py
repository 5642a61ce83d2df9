"""The secured Zenoh profile: a local test CA, per-node certificates and concrete profiles.

``python -m deploy.run.secure DIR [--port P]`` (docs/security.md) creates, with ``openssl``:

- ``DIR/ca.pem``: a self-signed test CA's certificate (EC P-256); its private key ``ca.key`` goes to a
  directory of its own, ``DIR-ca/`` beside DIR unless ``--ca-dir`` says otherwise (:func:`ca_dir`): DIR is
  what a host needs, and a host never gets the CA key;
- ``DIR/<name>.pem``, ``DIR/<name>.key`` for ``router`` and each node of :data:`NODES`: EC P-256
  certificates signed by that CA, common name ``<name>``, ``subjectAltName=DNS:localhost,IP:127.0.0.1``
  (plus any ``--host``), ``extendedKeyUsage=serverAuth,clientAuth``;
- ``DIR/router.json5`` and ``DIR/<node>.json5``: the templates of ``deploy/run/zenoh/secure/`` with
  ``@CERTS@`` replaced by DIR, ``@NODE@`` by the node and the TLS endpoint by ``--host`` / ``--port``.

Private keys are written mode 0600 and live only in DIR and the CA directory, chosen at run time: none is
ever committed (the tests make theirs in a temporary directory). This is a *test* CA: for real use,
issue the certificates from your own CA with the same common names and extensions.

:data:`ACCESS` is what the router's access control grants each subject (the topic table of docs/design.md, "Bus");
``tests/deploy/run/test_secure.py`` checks the template grants exactly that, and that it holds on the wire.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path

from common.errors import BusError
from common.topics import NODES as TOPIC_NODES
from common.topics import TELEMETRY, subscriptions

TEMPLATES = Path(__file__).parent / "zenoh" / "secure"
NODES = (*TOPIC_NODES, TELEMETRY)  #: subjects of the access control (certificate common names)
LAUNCHER = "launcher"  #: the observer of ``remanip run --secure``: reads everything, publishes nothing
ROUTER = "router"
DEFAULT_PORT = 7446  #: [-] the router's TLS port in the templates
HOSTS = ("localhost", "127.0.0.1")
DAYS = 30  #: [days] validity of the test certificates

#: subject -> (topics it publishes, topics it subscribes to); ``*`` is any one chunk. From the topic table
#: (common.topics): a node publishes its own topics (``<node>/*``) and subscribes to what it receives; the telemetry
#: bridge publishes its health and reads everything; the launcher only reads. A subject that publishes is also told
#: of every subscription the router admitted (egress ``declare_subscriber`` on ``remanip/*/**``, the template's
#: ``matching`` rule), wildcard ones included: without that its session drops what only a wildcard subscriber wants
ACCESS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    **{n: ((f"{n}/*",), subscriptions(n)) for n in TOPIC_NODES},
    TELEMETRY: ((f"{TELEMETRY}/health",), ("**",)),
    LAUNCHER: ((), ("**",)),
}


def _openssl(*args: str, cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise BusError("openssl is not installed (needed to create the test certificates)")
    r = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        raise BusError(f"openssl {args[0]} failed: {r.stderr.strip()[-400:]}")


def _key(path: Path) -> None:
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", path.name,
             cwd=path.parent)
    os.chmod(path, 0o600)


def ca_dir(out: Path) -> Path:
    """Where the CA key of the certificates in ``out`` lives by default: ``<out>-ca`` beside ``out``."""
    out = Path(out).resolve()
    return out.with_name(out.name + "-ca")


def _key_dir(key_dir: Path) -> None:
    """Make the CA key's own directory, readable by its owner only (mode 0700)."""
    key_dir.mkdir(parents=True, exist_ok=True)
    os.chmod(key_dir, 0o700)


def make_ca(out: Path, name: str = "ca", cn: str = "remanip test CA", days: int = DAYS,
            key_dir: Path | None = None) -> tuple[Path, Path]:
    """A self-signed CA ``out/<name>.pem`` with its key ``key_dir/<name>.key`` (default ``out``, mode 0700 when
    apart); returns (certificate, key)."""
    out.mkdir(parents=True, exist_ok=True)
    key_dir = Path(key_dir) if key_dir is not None else out
    if key_dir.resolve() != out.resolve():
        _key_dir(key_dir)
    cert, key = out / f"{name}.pem", key_dir / f"{name}.key"
    _key(key)
    _openssl("req", "-x509", "-new", "-key", str(key.resolve()), "-sha256", "-days", str(days), "-subj", f"/CN={cn}",
             "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
             "-out", cert.name, cwd=out)
    return cert, key


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        return False


def make_cert(out: Path, cn: str, ca: tuple[Path, Path], hosts: Iterable[str] = HOSTS,
              days: int = DAYS) -> tuple[Path, Path]:
    """``out/<cn>.pem`` (common name ``cn``, signed by ``ca``) and ``out/<cn>.key``; returns (certificate, key)."""
    out.mkdir(parents=True, exist_ok=True)
    cert, key, csr, ext = out / f"{cn}.pem", out / f"{cn}.key", out / f"{cn}.csr", out / f"{cn}.ext"
    sans = ",".join(f"IP:{h}" if _is_ip(h) else f"DNS:{h}" for h in hosts)
    ext.write_text(f"subjectAltName={sans}\nextendedKeyUsage=serverAuth,clientAuth\nbasicConstraints=CA:FALSE\n"
                   "keyUsage=critical,digitalSignature,keyEncipherment\n")
    _key(key)
    try:
        _openssl("req", "-new", "-key", key.name, "-subj", f"/CN={cn}", "-out", csr.name, cwd=out)
        _openssl("x509", "-req", "-in", csr.name, "-CA", str(ca[0].resolve()), "-CAkey", str(ca[1].resolve()),
                 "-set_serial", str(int.from_bytes(os.urandom(8), "big")), "-days", str(days), "-sha256",
                 "-extfile", ext.name, "-out", cert.name, cwd=out)
    finally:
        csr.unlink(missing_ok=True)
        ext.unlink(missing_ok=True)
    return cert, key


def make_certs(out: Path, names: Iterable[str] = (ROUTER, *NODES, LAUNCHER), hosts: Iterable[str] = HOSTS,
               days: int = DAYS, key_dir: Path | None = None) -> dict[str, tuple[Path, Path]]:
    """The test CA (its key in ``key_dir``, default :func:`ca_dir`) and a certificate per name in ``out``;
    returns ``{name: (certificate, key)}`` (``"ca"`` too)."""
    hosts = tuple(hosts)
    ca = make_ca(out, days=days, key_dir=ca_dir(out) if key_dir is None else key_dir)
    return {"ca": ca, **{n: make_cert(out, n, ca, hosts, days) for n in names}}


def render(template: str | Path, certs: Path, node: str = "", endpoint: str | None = None) -> str:
    """The text of a secure ``template`` (a file, or a name in deploy/run/zenoh/secure/) for ``node``.

    ``@CERTS@`` becomes the absolute path of ``certs``, ``@NODE@`` becomes ``node``; ``endpoint``
    (``tls/HOST:PORT``) replaces the template's ``tls/127.0.0.1:7446``.
    """
    path = Path(template) if Path(template).is_file() else TEMPLATES / f"{template}.json5"
    text = path.read_text()
    if "@NODE@" in text and not node:
        raise BusError(f"{path.name} is a node template: say which node")
    text = text.replace("@CERTS@", json.dumps(str(Path(certs).resolve()))[1:-1]).replace("@NODE@", node)
    if endpoint is not None:
        text = text.replace(f"tls/127.0.0.1:{DEFAULT_PORT}", endpoint)
    return text


def write_profiles(out: Path, endpoint: str | None = None,
                   nodes: Iterable[str] = (*NODES, LAUNCHER)) -> dict[str, Path]:
    """``out/router.json5`` and ``out/<node>.json5`` for the certificates in ``out``; returns ``{name: path}``."""
    files = {ROUTER: out / "router.json5"}
    files[ROUTER].write_text(render("router", out, endpoint=endpoint))
    for n in nodes:
        files[n] = out / f"{n}.json5"
        files[n].write_text(render("node", out, n, endpoint))
    return files


def issue(out: Path, sans: Mapping[str, Iterable[str]], key_dir: Path | None = None) -> None:
    """``out/<name>.pem`` and ``.key`` for each name of ``sans`` (its subjectAltName hosts), keeping the CA and the
    certificates already in ``out``: a missing one is issued by that CA (a directory without a CA gets a new one). The
    CA key lives in ``key_dir`` (default :func:`ca_dir`); a ``ca.key`` found in ``out`` (the layout before the split)
    is moved there, never left beside the node keys. Raises BusError when a certificate is missing and ``out`` has a
    CA certificate but its key is nowhere."""
    out.mkdir(parents=True, exist_ok=True)
    key_dir = ca_dir(out) if key_dir is None else Path(key_dir)
    if (out / "ca.key").exists() and key_dir.resolve() != out.resolve():
        _key_dir(key_dir)
        shutil.move(str(out / "ca.key"), str(key_dir / "ca.key"))
        print(f"secure: moved the CA key out of {out} to {key_dir} (a host never needs it)", file=sys.stderr)
    if not (out / "ca.pem").exists():
        ca, missing = make_ca(out, key_dir=key_dir), list(sans)
    else:
        missing = [n for n in sans if not (out / f"{n}.pem").exists() or not (out / f"{n}.key").exists()]
        if missing and not (key_dir / "ca.key").exists():
            raise BusError(f"{out} lacks the certificates of {', '.join(missing)} and the CA key to issue them "
                           f"is not in {key_dir}")
        ca = (out / "ca.pem", key_dir / "ca.key")
    for n in missing:
        make_cert(out, n, ca, sans[n])


def subject_alt_names(cert: Path) -> tuple[str, ...]:
    """The DNS names and IP addresses a certificate's subjectAltName lists (``openssl x509 -ext``)."""
    exe = shutil.which("openssl")
    if exe is None:
        raise BusError("openssl is not installed (needed to read the certificates)")
    r = subprocess.run([exe, "x509", "-in", str(cert), "-noout", "-ext", "subjectAltName"], capture_output=True,
                       text=True)
    if r.returncode != 0:
        raise BusError(f"cannot read {cert}: {r.stderr.strip()[-400:]}")
    return tuple(item.split(":", 1)[1].strip() for line in r.stdout.splitlines()[1:] for item in line.split(",")
                 if ":" in item)


def ensure(out: Path, port: int, host: str = "127.0.0.1", key_dir: Path | None = None) -> dict[str, Path]:
    """Profiles in ``out`` for a router on ``tls/<host>:<port>``, keeping the CA and certificates already there
    (:func:`issue`): ``remanip run --secure DIR``, run after run on a fresh port."""
    hosts = tuple(dict.fromkeys((*HOSTS, host)))
    issue(out, {n: hosts for n in (ROUTER, *NODES, LAUNCHER)}, key_dir)
    return write_profiles(out, f"tls/{host}:{port}")


def setup(out: Path, port: int = DEFAULT_PORT, host: str = "127.0.0.1", extra_hosts: Iterable[str] = (),
          days: int = DAYS, key_dir: Path | None = None) -> dict[str, Path]:
    """Certificates and profiles in ``out`` for a router on ``tls/<host>:<port>`` (the CA key in ``key_dir``,
    default :func:`ca_dir`); returns the profiles."""
    make_certs(out, hosts=dict.fromkeys((*HOSTS, host, *extra_hosts)), days=days, key_dir=key_dir)
    return write_profiles(out, f"tls/{host}:{port}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.run.secure", description="Create a test CA, per-node "
                                 "certificates and the secured Zenoh profiles in DIR (docs/security.md).")
    ap.add_argument("dir", type=Path, help="where the keys, certificates and profiles go (not in the repository)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"router TLS port (default {DEFAULT_PORT})")
    ap.add_argument("--host", default="127.0.0.1", help="router address the nodes connect to (default 127.0.0.1)")
    ap.add_argument("--san", action="append", default=[], help="extra subjectAltName host or IP (repeatable)")
    ap.add_argument("--days", type=int, default=DAYS, help=f"certificate validity (default {DAYS} days)")
    ap.add_argument("--ca-dir", type=Path, default=None,
                    help="where the CA's private key goes (default: DIR-ca beside DIR; never inside DIR)")
    ap.add_argument("--force", action="store_true", help="overwrite an existing CA in DIR")
    a = ap.parse_args(argv)
    key_dir = a.ca_dir if a.ca_dir is not None else ca_dir(a.dir)
    if a.dir.exists() and key_dir.resolve() == a.dir.resolve():
        print(f"error: --ca-dir must not be DIR itself ({a.dir}): a host gets DIR, never the CA key", file=sys.stderr)
        return 2
    if ((a.dir / "ca.pem").exists() or (key_dir / "ca.key").exists()) and not a.force:
        print(f"error: {a.dir} already holds a CA (ca.pem, key in {key_dir}); --force replaces it", file=sys.stderr)
        return 2
    try:
        files = setup(a.dir, a.port, a.host, a.san, a.days, key_dir=key_dir)
    except BusError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    ep = f"tls/{a.host}:{a.port}"
    print(f"test CA, certificates ({', '.join([ROUTER, *NODES, LAUNCHER])}) and profiles in {a.dir.resolve()}; "
          f"the CA key in {key_dir.resolve()} (keep it off the robots):")
    print(f"  remanip router --profile {files[ROUTER]}")
    for n in NODES:
        cmd = "telemetry --save run.rrd" if n == "telemetry" else f"{n} --scenario paper"
        print(f"  remanip {cmd} --zenoh {files[n]}")
    print(f"(router on {ep}; private keys are mode 0600: keep DIR out of version control; or all in one: "
          f"remanip run --secure {a.dir})")
    return 0


if __name__ == "__main__":
    sys.exit(main())


def allows(acl: dict, cn: str, message: str, flow: str, key: str) -> bool:
    """Whether a router's access control ``acl`` (its ``access_control`` section, allow rules only) lets the subject
    with certificate common name ``cn`` do ``message`` on ``key`` in ``flow``, as Zenoh judges it: a rule of one of
    the subject's policies whose key expression *includes* ``key``; else the default permission. The tests of both
    secured profiles check the generated rules against the topic table with it."""
    import zenoh

    subjects = {s["id"] for s in acl["subjects"] if cn in s.get("cert_common_names", [])}
    rules = {r for p in acl["policies"] if subjects & set(p["subjects"]) for r in p["rules"]}
    ke = zenoh.KeyExpr(key)
    for r in acl["rules"]:
        if r["id"] in rules and message in r["messages"] and flow in r.get("flows", ["ingress", "egress"]):
            if any(zenoh.KeyExpr(k).includes(ke) for k in r["key_exprs"]):
                return r["permission"] == "allow"
    return acl["default_permission"] == "allow"


def listed(patterns, topic: str, robot: str) -> bool:
    """Whether ``topic`` (after ``remanip/<robot>/``) is one of ``patterns`` (topics, wildcards allowed)."""
    import zenoh

    key = zenoh.KeyExpr(f"remanip/{robot}/{topic}")
    return any(zenoh.KeyExpr(f"remanip/*/{p}").includes(key) for p in patterns)
