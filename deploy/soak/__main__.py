"""``python -m deploy.soak [OPTIONS]``: the same command as ``remanip soak [OPTIONS]`` (``deploy/cli/soak.py``;
``--two-host`` soaks the two-host profile), for a tree without the ``remanip`` entry point installed."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> None:
    from deploy.cli import app

    app(["soak", *(sys.argv[1:] if argv is None else argv)], prog_name="python -m deploy.soak")


if __name__ == "__main__":
    main()
