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
from typing import Any

from common.errors import ScenarioError
from common.scenario import Scenario, from_dict
from deploy.telemetry.recording import scenario_to_dict

#: keys --set does not take: the seed is a dimension of its own (--seeds)
RESERVED = {"seed": "the seed is set with --seeds"}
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
    setting: tuple[tuple[str, str], ...]  #: (key, value as given) of each override
    scenario: dict[str, Any]  #: scenario_to_dict of the run's scenario, seed included
    source: str = ""
    record: bool = False

    @property
    def variant(self) -> tuple[str, tuple[tuple[str, str], ...]]:
        """The run's variant: its scenario and overrides (everything but the seed)."""
        return self.scenario_name, self.setting

    def build(self) -> Scenario:
        """The run's scenario (validated again)."""
        return from_dict(copy.deepcopy(self.scenario), name=self.scenario_name, src=self.source)


def variant_label(variant: tuple[str, tuple[tuple[str, str], ...]]) -> str:
    """``paper`` or ``paper, arm.feedforward=true``."""
    name, setting = variant
    return ", ".join([name, *(f"{k}={v}" for k, v in setting)])


def plan(scenarios: list[Scenario], seeds: tuple[int, ...], overrides: list[Override],
         record: bool = False) -> list[RunSpec]:
    """Every run, scenario-major then variant then seed; each variant is built and validated once here."""
    keys = [o.key for o in overrides]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ScenarioError(dup, "given in two --set options (give its values in one: KEY=V1,V2)")
    if not seeds:
        raise ScenarioError("--seeds", "no seed given")
    names = [sc.name for sc in scenarios]
    if len(set(names)) != len(names):
        raise ScenarioError("--scenario", "the same scenario name is given twice")
    runs: list[RunSpec] = []
    for sc in scenarios:
        for combo in itertools.product(*[list(zip(o.texts, o.values)) for o in overrides]):
            values = {o.key: v for o, (_, v) in zip(overrides, combo)}
            setting = tuple((o.key, t) for o, (t, _) in zip(overrides, combo))
            variant = apply_overrides(sc, values)
            for seed in seeds:
                run = dataclasses.replace(variant, seed=seed)
                runs.append(RunSpec(run_id(sc.name, setting, seed), sc.name, seed, setting,
                                    scenario_to_dict(run), sc.source, record))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):  # pragma: no cover - distinct texts give distinct ids (digest)
        raise ScenarioError("--set", "two runs would share one id")
    return runs
