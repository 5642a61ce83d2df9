"""The import graph of the five packages, read from the source (ast; nothing is imported): no cycle, and no
private name taken across modules (docs/style.md, habit 9).

Every import counts, wherever it stands (module level, inside a function, under ``TYPE_CHECKING``): a deferred
import hides a cycle from the interpreter, not from the reader.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "rt_arm", "base_host", "sim_plant", "deploy")
#: deploy's layers, lowest first (docs/architecture.md, "Packages and imports"): a module of deploy imports from its
#: own package, from a lower layer, and from the packages below deploy; never from a higher layer nor from another
#: package of its own layer. A package's ``__main__`` is an entry point: it stands with the commands.
DEPLOY_LAYERS: tuple[tuple[tuple[str, ...], str], ...] = (
    (("scenarios", "factory", "telemetry", "netsim"),
     "the parts: the shipped scenarios, the nodes of a scenario, Rerun bridge and recordings, the emulated network"),
    (("report", "bag"), "reads what a run recorded and judges it (summary.json, figures, tables, the progress "
                        "check); the bus recording (bus.mcap: record, replay a node, publish)"),
    (("simulate", "run"), "the two ways to run a scenario: one process on a virtual clock, or supervised processes"),
    (("compare", "soak", "faults", "bench", "introspect", "sweep"),
     "experiments and tools, each built on runs, not on another"),
    (("cli",), "the commands: the one place that may use all of the above"),
)


def modules(root: Path = ROOT) -> dict[str, Path]:
    """Dotted module name -> source file, for every module of :data:`PACKAGES` (a package is its __init__)."""
    out: dict[str, Path] = {}
    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _absolute(mod: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    """The absolute module a ``from ... import`` names (resolving a relative import against ``mod``)."""
    if not node.level:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[:len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


@functools.cache
def _parse(f: Path) -> ast.Module:
    return ast.parse(f.read_text(encoding="utf-8"), filename=str(f))


def imports(mods: dict[str, Path]) -> tuple[dict[str, set[str]], list[str], dict[tuple[str, str], int]]:
    """(edges: module -> the project modules it imports; private: "where: from X import _y" lines;
    line of each edge's first import)."""
    edges: dict[str, set[str]] = {m: set() for m in mods}
    private: list[str] = []
    where: dict[tuple[str, str], int] = {}

    def add(src: str, dst: str, line: int) -> None:
        if dst in mods and dst != src:
            edges[src].add(dst)
            where.setdefault((src, dst), line)

    for m, f in mods.items():
        is_pkg = f.name == "__init__.py"
        tree = _parse(f)
        aliases: dict[str, str] = {}  # local name -> project module it is bound to
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    add(m, a.name, node.lineno)
                    if a.name in mods:
                        aliases[a.asname or a.name] = a.name
            elif isinstance(node, ast.ImportFrom):
                src = _absolute(m, is_pkg, node)
                if src.split(".")[0] not in PACKAGES:
                    continue
                for a in node.names:
                    sub = f"{src}.{a.name}"
                    if sub in mods:  # from package import module
                        add(m, sub, node.lineno)
                        aliases[a.asname or a.name] = sub
                    else:
                        add(m, src, node.lineno)
                        if a.name.startswith("_") and not a.name.startswith("__") and src != m:
                            private.append(f"{f.relative_to(ROOT)}:{node.lineno}: from {src} import {a.name}")
        for node in ast.walk(tree):  # module._name through an imported module
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                    and node.attr.startswith("_") and not node.attr.startswith("__")):
                private.append(f"{f.relative_to(ROOT)}:{node.lineno}: {aliases[node.value.id]}.{node.attr}")
    return edges, private, where


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_walk_sees_the_packages():
    """The graph is not vacuous: every package is found, and known edges are there."""
    mods = modules()
    assert {m.split(".")[0] for m in mods} == set(PACKAGES)
    assert len(mods) > 60
    edges, _, _ = imports(mods)
    assert "common.messages" in edges["rt_arm.node"]
    assert "deploy.faults.check" in edges["deploy.faults.mesh"]


def test_the_checks_catch_a_cycle_and_a_private_import(tmp_path):
    """The detectors themselves: a two-module cycle and a private import are found."""
    pkg = tmp_path / "common"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from common.b import _g\n")
    (pkg / "b.py").write_text("from common import a\n")
    mods = {"common": pkg / "__init__.py", "common.a": pkg / "a.py", "common.b": pkg / "b.py"}
    global ROOT
    root, ROOT = ROOT, tmp_path
    try:
        edges, private, _ = imports(mods)
    finally:
        ROOT = root
    assert cycles(edges) == [["common.a", "common.b"]]
    assert private == ["common/a.py:2: from common.b import _g"]


def test_no_import_cycles():
    edges, _, where = imports(modules())
    found = cycles(edges)
    detail = []
    for comp in found:
        detail.append(" <-> ".join(comp) + ": " + ", ".join(
            f"{a} -> {b} (line {where[a, b]})" for a in comp for b in sorted(edges[a]) if b in comp))
    assert not found, "import cycles:\n" + "\n".join(detail)


def test_the_layers():
    """docs/architecture.md: deploy -> rt_arm, base_host, sim_plant -> common; common imports none of the others,
    and the three process packages never import each other (what they share is a message on the bus)."""
    edges, _, where = imports(modules())
    allowed = {"common": {"common"}, "rt_arm": {"rt_arm", "common"}, "base_host": {"base_host", "common"},
               "sim_plant": {"sim_plant", "common"}, "deploy": set(PACKAGES)}
    bad = [f"{a} -> {b} (line {where[a, b]})" for a, bs in edges.items() for b in sorted(bs)
           if b.split(".")[0] not in allowed[a.split(".")[0]]]
    assert not bad, "imports across the layers:\n" + "\n".join(bad)


def deploy_package(mod: str) -> str:
    """The package of deploy a module belongs to for :data:`DEPLOY_LAYERS` (``deploy.run.launcher`` -> ``run``;
    ``deploy.simulate`` -> ``simulate``; any ``__main__`` -> ``cli``); "" for ``deploy`` itself and non-deploy."""
    parts = mod.split(".")
    if parts[0] != "deploy" or len(parts) < 2:
        return ""
    return "cli" if parts[-1] == "__main__" else parts[1]


def layer_violations(edges: dict[str, set[str]], where: dict[tuple[str, str], int],
                     layers=DEPLOY_LAYERS) -> list[str]:
    """The imports between deploy's packages that :data:`DEPLOY_LAYERS` does not allow, and the deploy packages
    it does not place, one line each."""
    level = {pkg: k for k, (pkgs, _) in enumerate(layers) for pkg in pkgs}
    bad = sorted(f"{p} (from {m}): not in DEPLOY_LAYERS" for m in edges
                 if (p := deploy_package(m)) and p not in level)
    for a, bs in sorted(edges.items()):
        pa = deploy_package(a)
        for b in sorted(bs):
            pb = deploy_package(b)
            if not pa or not pb or pa == pb or pa not in level or pb not in level:
                continue
            if level[pb] > level[pa]:
                bad.append(f"{a} -> {b} (line {where[a, b]}): {pa} (layer {level[pa]}) imports the higher {pb} "
                           f"(layer {level[pb]})")
            elif level[pb] == level[pa]:
                bad.append(f"{a} -> {b} (line {where[a, b]}): {pa} and {pb} share layer {level[pa]}")
    return bad


def test_the_layer_check_catches_an_upward_and_a_sideways_import():
    """The detector itself, on made-up edges: up a layer, across one layer, an unplaced package; down is fine."""
    edges = {"deploy.report.summary": {"deploy.simulate"}, "deploy.soak.runner": {"deploy.bench.loop",
                                                                                 "deploy.run.process"},
             "deploy.extra": {"deploy.factory"}, "deploy.soak.__main__": {"deploy.cli"}, "deploy.cli": set()}
    where = {(a, b): 1 for a, bs in edges.items() for b in bs}
    bad = layer_violations(edges, where)
    assert bad == ["extra (from deploy.extra): not in DEPLOY_LAYERS",
                   "deploy.report.summary -> deploy.simulate (line 1): report (layer 1) imports the higher simulate "
                   "(layer 2)",
                   "deploy.soak.runner -> deploy.bench.loop (line 1): soak and bench share layer 3"], bad


def test_deploy_keeps_its_layers():
    """Every package of deploy has a layer, and no import of deploy runs up a layer or across one."""
    mods = modules()
    assert {deploy_package(m) for m in mods} - {""} == {p for pkgs, _ in DEPLOY_LAYERS for p in pkgs}
    edges, _, where = imports(mods)
    bad = layer_violations(edges, where)
    assert not bad, "imports against deploy's layers (DEPLOY_LAYERS):\n" + "\n".join(bad)


def test_no_private_names_across_modules():
    _, private, _ = imports(modules())
    assert not private, "private names taken across modules:\n" + "\n".join(private)


def test_the_base_the_launcher_and_a_scenario_check_do_without_pinocchio():
    """common.puma560 loads Pinocchio only where its model is used (about 50 MB of RSS): the reach constants a
    scenario check reads, the base node, the launcher and the telemetry bridge do not pull it in."""
    import subprocess
    import sys

    code = ("import sys, base_host.node, deploy.run.launcher, deploy.telemetry.bridge, deploy.scenarios\n"
            "deploy.scenarios.resolve('paper')\nprint('pinocchio' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
