"""The scenarios shipped with remanip (TOML files beside this module) and name resolution."""

from __future__ import annotations

from pathlib import Path

from common.errors import ScenarioError
from common.scenario import Scenario, load

DIR = Path(__file__).parent


def names() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(p.stem for p in DIR.glob("*.toml"))


def resolve(name_or_file: str) -> Scenario:
    """Load a shipped scenario by name (``paper``) or any scenario file by path."""
    p = Path(name_or_file)
    if p.suffix == ".toml" or p.exists():
        return load(p)
    shipped = DIR / f"{name_or_file}.toml"
    if shipped.exists():
        return load(shipped)
    raise ScenarioError("scenario", f"no shipped scenario {name_or_file!r} and no such file "
                        f"(shipped: {', '.join(names())})")
