"""The runs of a sweep: the Cartesian product of the scenarios, the seeds and the overrides.

An override is any key of a scenario file, dotted (``arm.feedforward``, ``duration``, ``start.base``,
``obstacles.0.radius``: a number indexes an array of tables), with one or more values in TOML syntax
(``true``, ``0.2``, ``[0.1, 0.0, 0.0]``; a word that is not TOML is taken as a string). It is applied to the
scenario's own mapping (:func:`deploy.telemetry.recording.scenario_to_dict`) and the result is built again with
:func:`common.scenario.from_dict`, so a bad key or value gets the scenario's own :class:`ScenarioError` (the
key, and the keys that are known), before any run starts.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.errors import ScenarioError
from common.scenario import Scenario, from_dict
from deploy.scenarios import toml_text
from deploy.telemetry.recording import scenario_to_dict

#: keys --set does not take: the seed is a dimension of its own (--seeds)
RESERVED = {"seed": "the seed is set with --seeds"}
#: the shipped plans (``remanip sweep --plan NAME``)
PLANS = Path(__file__).resolve().parents[1] / "scenarios" / "plans"
#: a run id longer than this is cut and given a digest (file names stay short)
MAX_ID = 120


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"1-100"``, ``"3"``, ``"1-5,9,12-13"`` -> the seeds in order, each once (integers >= 0)."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", part)
        if not m:
            raise ScenarioError("--seeds", f"{part!r} is not a seed or a range A-B of seeds (integers >= 0)")
        a = int(m[1])
        b = int(m[2]) if m[2] is not None else a
        if b < a:
            raise ScenarioError("--seeds", f"range {part!r} runs backwards")
        seeds.extend(s for s in range(a, b + 1) if s not in seeds)
    return tuple(seeds)


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` at the commas outside brackets and quotes (``[0.1,0],[0.2,0]`` is two values)."""
    out, depth, quote, cur = [], 0, "", ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return out


def parse_value(text: str) -> Any:
    """A value in TOML syntax (``true``, ``0.2``, ``[1, 2]``, ``"x"``); anything else is the text itself."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


@dataclass(frozen=True)
class Override:
    """One ``--set KEY=V1,V2`` option: the dotted key and its values (text as given, and parsed)."""

    key: str
    texts: tuple[str, ...]

    @property
    def values(self) -> tuple[Any, ...]:
        return tuple(parse_value(t) for t in self.texts)


def parse_set(option: str) -> Override:
    """``KEY=V1,V2`` -> an :class:`Override`; a malformed option raises ScenarioError naming it."""
    key, eq, rest = option.partition("=")
    key = key.strip()
    if not eq or not key:
        raise ScenarioError("--set", f"{option!r} is not KEY=V1,V2,... (a dotted scenario key, e.g. "
                            "arm.feedforward=true,false)")
    if key.split(".")[0] in RESERVED:
        raise ScenarioError(key, RESERVED[key.split(".")[0]])
    texts = tuple(split_values(rest))
    if any(not t for t in texts):
        raise ScenarioError(key, f"--set {option!r} has an empty value")
    return Override(key, texts)


def set_key(d: dict[str, Any], key: str, value: Any, src: str = "") -> None:
    """Set the dotted ``key`` in the scenario mapping ``d`` (in place); a number indexes an array of tables.

    A missing table is created (so that from_dict names the unknown key with the known ones); a key that runs
    through a value that is not a table, or an index out of range, raises ScenarioError."""
    parts = key.split(".")
    node: Any = d
    for i, part in enumerate(parts):
        where = ".".join(parts[:i + 1])
        last = i == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(where, f"{part!r} is not an index of this array (0 to {len(node) - 1})", src)
            idx: Any = int(part)
        elif isinstance(node, dict):
            idx = part
            if not part:
                raise ScenarioError(key, "empty part in the dotted key", src)
        else:
            raise ScenarioError(".".join(parts[:i]), f"is a value, not a table: {key} cannot be set", src)
        if last:
            node[idx] = value
        else:
            if isinstance(node, dict) and idx not in node:
                node[idx] = {}
            node = node[idx]


def apply_overrides(sc: Scenario, values: dict[str, Any]) -> Scenario:
    """``sc`` with each dotted key of ``values`` set, built and validated again (ScenarioError: the key and why)."""
    if not values:
        return sc
    d = copy.deepcopy(scenario_to_dict(sc))
    for k, v in values.items():
        set_key(d, k, v, sc.source)
    return from_dict(d, name=sc.name, src=sc.source)


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=+-]", "~", text)


def run_id(scenario: str, setting: tuple[tuple[str, str], ...], seed: int) -> str:
    """A file-safe id, readable: ``paper__arm.feedforward=true__seed=003``. Where the text had to be changed
    (brackets, spaces) or cut, a digest of the exact text keeps ids apart."""
    exact = "__".join([scenario, *(f"{k}={v}" for k, v in setting), f"seed={seed:03d}"])
    safe = _safe(exact)
    if safe == exact and len(safe) <= MAX_ID:
        return safe
    digest = hashlib.sha1(exact.encode()).hexdigest()[:8]
    return f"{safe[:MAX_ID]}~{digest}"


@dataclass(frozen=True)
class RunSpec:
    """One run: what a worker needs (the scenario as a mapping: workers may be other machines) and its labels."""

    run_id: str
    scenario_name: str
    seed: int
    setting: tuple[tuple[str, str], ...]  #: (key, value as given) of each --set override
    scenario: dict[str, Any]  #: scenario_to_dict of the run's scenario, seed included
    source: str = ""
    record: bool = False
    name: str = ""  #: a plan's variant name ("": the scenario's name)
    fixed: tuple[tuple[str, str], ...] = ()  #: (key, value in TOML) of the plan variant's own overrides

    @property
    def variant_name(self) -> str:
        return self.name or self.scenario_name

    @property
    def variant(self) -> tuple[str, tuple[tuple[str, str], ...]]:
        """The run's variant: its name (a plan's variant, or the scenario) and --set overrides (all but the seed)."""
        return self.variant_name, self.setting

    def build(self) -> Scenario:
        """The run's scenario (validated again)."""
        return from_dict(copy.deepcopy(self.scenario), name=self.scenario_name, src=self.source)


def variant_label(variant: tuple[str, tuple[tuple[str, str], ...]]) -> str:
    """``paper`` or ``paper, arm.feedforward=true``."""
    name, setting = variant
    return ", ".join([name, *(f"{k}={v}" for k, v in setting)])


@dataclass(frozen=True)
class Variant:
    """A named variant of a plan: a scenario with overrides of its own (dotted key -> value, as in TOML)."""

    name: str
    scenario: Scenario
    values: tuple[tuple[str, Any], ...] = ()

    @property
    def fixed(self) -> tuple[tuple[str, str], ...]:
        return tuple((k, toml_text(v)) for k, v in self.values)


def plan(scenarios: list[Scenario], seeds: tuple[int, ...], overrides: list[Override],
         record: bool = False) -> list[RunSpec]:
    """Every run, scenario-major then variant then seed; each variant is built and validated once here."""
    names = [sc.name for sc in scenarios]
    if len(set(names)) != len(names):
        raise ScenarioError("--scenario", "the same scenario name is given twice")
    return plan_variants([Variant("", sc) for sc in scenarios], seeds, overrides, record)


def plan_variants(variants: list[Variant], seeds: tuple[int, ...], overrides: list[Override],
                  record: bool = False) -> list[RunSpec]:
    """Every run of ``variants`` (a plan's, or one a scenario), each crossed with the --set ``overrides`` and the
    seeds: variant-major, then the overrides' product, then the seed. A variant's own overrides are applied first,
    then the --set ones; each combination is built and validated once here."""
    keys = [o.key for o in overrides]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ScenarioError(dup, "given in two --set options (give its values in one: KEY=V1,V2)")
    if not seeds:
        raise ScenarioError("--seeds", "no seed given")
    runs: list[RunSpec] = []
    for var in variants:
        sc = var.scenario
        own = dict(var.values)
        if clash := next((k for k in keys if k in own), None):
            raise ScenarioError(clash, f"set by the plan's variant {var.name!r} and by --set (give it in one place)")
        for combo in itertools.product(*[list(zip(o.texts, o.values)) for o in overrides]):
            values = {**own, **{o.key: v for o, (_, v) in zip(overrides, combo)}}
            setting = tuple((o.key, t) for o, (t, _) in zip(overrides, combo))
            built = apply_overrides(sc, values)
            for seed in seeds:
                run = dataclasses.replace(built, seed=seed)
                runs.append(RunSpec(run_id(var.name or sc.name, setting, seed), sc.name, seed, setting,
                                    scenario_to_dict(run), sc.source, record, var.name, var.fixed))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise ScenarioError("--scenario", f"two runs would share the id {dup!r} (a plan's variant named as a "
                            "scenario of the same sweep?)")
    return runs


#: the keys of a plan file
PLAN_KEYS = {"description", "seeds", "table", "set", "variant"}
VARIANT_KEYS = {"name", "scenario", "set"}


@dataclass(frozen=True)
class Plan:
    """A named set of variants (``remanip sweep --plan``): a TOML file, shipped under deploy/scenarios/plans/::

        description = "..."
        seeds = "1-5"                            # the default of --seeds (optional)
        table = "robustness"                     # the default of --table (optional)
        set = ["localisation.landmarks=true,false"]   # --set options crossed with every variant (optional)

        [[variant]]
        name = "off3"                            # file-safe, unique: the run ids' and the table's name of it
        scenario = "tracking"                    # a shipped scenario, or a TOML file beside the plan
        [variant.set]                            # its own overrides: dotted keys, or tables as in a scenario file
        "world.obstacles" = [{type = "circle", centre = [1.23, -0.15], radius = 0.1}]
    """

    name: str
    source: str
    variants: tuple[Variant, ...]
    overrides: tuple[Override, ...] = ()
    seeds: tuple[int, ...] | None = None
    table: str | None = None
    description: str = ""


def flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """A variant's ``set`` table as (dotted key, value): tables are descended, anything else (arrays of tables
    included) is a value: ``{"world": {"start_error": [..]}}`` and ``{"world.start_error": [..]}`` are the same."""
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        out += flatten(v, key + ".") if isinstance(v, dict) and v else [(key, v)]
    return out


def plan_path(name_or_file: str) -> Path:
    """A shipped plan's file (``robustness``: deploy/scenarios/plans/robustness.toml) or the file named."""
    from deploy.scenarios import DIR, is_file_arg

    if not is_file_arg(name_or_file) and (PLANS / f"{name_or_file}.toml").is_file():
        return PLANS / f"{name_or_file}.toml"
    if Path(name_or_file).is_file():
        return Path(name_or_file)
    shipped = ", ".join(sorted(p.stem for p in PLANS.glob("*.toml")))
    raise ScenarioError("--plan", f"no shipped plan {name_or_file!r} and no such file (shipped: {shipped}; "
                        f"in {PLANS.relative_to(DIR.parent.parent)})")


def load_plan(name_or_file: str) -> Plan:
    """Read and check a plan (:class:`Plan`); every variant is built with its overrides, so a bad key or value is
    a ScenarioError naming the variant and the key before any run starts."""
    from deploy.scenarios import is_file_arg, resolve

    path = plan_path(name_or_file)
    src = str(path)
    try:
        d = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ScenarioError("--plan", f"cannot read: {e.strerror or e}", src) from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError("--plan", f"not valid TOML: {e}", src) from None
    if bad := sorted(set(d) - PLAN_KEYS):
        raise ScenarioError(bad[0], f"unknown key of a plan (known: {', '.join(sorted(PLAN_KEYS))})", src)
    seeds = d.get("seeds")
    if seeds is not None and not isinstance(seeds, str):
        raise ScenarioError("seeds", f"must be a string as --seeds takes it (\"1-5\"), got {seeds!r}", src)
    table = d.get("table")
    if table is not None and not isinstance(table, str):
        raise ScenarioError("table", f"must be a table's name, got {table!r}", src)
    sets = d.get("set", [])
    if not isinstance(sets, list) or not all(isinstance(x, str) for x in sets):
        raise ScenarioError("set", "must be a list of --set options as strings (\"KEY=V1,V2\")", src)
    raw = d.get("variant")
    if not isinstance(raw, list) or not raw or not all(isinstance(v, dict) for v in raw):
        raise ScenarioError("variant", "a plan needs at least one [[variant]] table", src)
    variants: list[Variant] = []
    for i, v in enumerate(raw):
        where = f"variant.{i}"
        if bad := sorted(set(v) - VARIANT_KEYS):
            raise ScenarioError(f"{where}.{bad[0]}", f"unknown key of a variant (known: "
                                f"{', '.join(sorted(VARIANT_KEYS))})", src)
        name, scenario, own = v.get("name"), v.get("scenario"), v.get("set", {})
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name):
            raise ScenarioError(f"{where}.name", f"must be a file-safe name (letters, digits, . _ -), got {name!r}",
                                src)
        if any(x.name == name for x in variants):
            raise ScenarioError(f"{where}.name", f"{name!r} is the name of an earlier variant", src)
        if not isinstance(scenario, str):
            raise ScenarioError(f"{where}.scenario", "must name a shipped scenario or a TOML file", src)
        if not isinstance(own, dict):
            raise ScenarioError(f"{where}.set", "must be a table of scenario keys", src)
        if is_file_arg(scenario) and not Path(scenario).is_absolute():
            scenario = str(path.parent / scenario)
        values = tuple(flatten(own))
        if bad_key := next((k for k, _ in values if k.split(".")[0] in RESERVED), None):
            raise ScenarioError(f"{where}.set.{bad_key}", RESERVED[bad_key.split(".")[0]], src)
        try:
            sc = resolve(scenario)
            apply_overrides(sc, dict(values))
        except ScenarioError as e:
            raise ScenarioError(f"variant {name!r}", str(e), src) from None
        variants.append(Variant(name, sc, values))
    return Plan(path.stem, src, tuple(variants), tuple(parse_set(x) for x in sets),
                parse_seeds(seeds) if seeds is not None else None, table, str(d.get("description", "")))
