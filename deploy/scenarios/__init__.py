"""The scenarios shipped with remanip (TOML files beside this module) and name resolution."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from common.errors import ScenarioError
from common.scenario import Scenario, load

DIR = Path(__file__).parent


def names() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(p.stem for p in DIR.glob("*.toml"))


def is_file_arg(arg: str) -> bool:
    """Whether a ``--scenario`` argument names a file rather than a shipped scenario.

    An argument that looks like a path (a slash, or ending ``.toml``) is a file; otherwise a shipped name wins
    (a directory or file ``paper`` in the working directory does not shadow ``paper``), and any other name is a
    file if one of that name exists."""
    if arg.endswith(".toml") or "/" in arg or (os.altsep is not None and os.altsep in arg):
        return True
    return not (DIR / f"{arg}.toml").is_file() and Path(arg).is_file()


def resolve(name_or_file: str) -> Scenario:
    """Load a shipped scenario by name (``paper``) or any scenario file by path (:func:`is_file_arg`)."""
    if is_file_arg(name_or_file):
        return load(Path(name_or_file))
    shipped = DIR / f"{name_or_file}.toml"
    if shipped.is_file():
        return load(shipped)
    raise ScenarioError("scenario", f"no shipped scenario {name_or_file!r} and no such file "
                        f"(shipped: {', '.join(names())})")


def toml_text(v: object) -> str:
    """``v`` written as a TOML value (what :func:`parse_value` reads back): true, 0.1, "x", [1, 2], {a = 1}."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_text(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k if re.fullmatch(r'[A-Za-z0-9_-]+', k) else json.dumps(k)} = {toml_text(x)}"
                               for k, x in v.items()) + "}"
    return str(v)  # a date or time: from_dict refuses it before this is shown
