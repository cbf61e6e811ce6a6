"""The ``workbench`` command: one sub-command per module in this package.

Each ``workbench/cli/<name>.py`` defines ``register(subparsers)``, which adds its parser and
sets ``func(args) -> int``. Errors the user can cause (:class:`WorkbenchError`) print one
line and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ..errors import WorkbenchError

COMMANDS = ("experiment", "identify", "modal", "fit", "design", "validate", "demo")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="workbench",
        description="Modal modeling and control design for precision motion systems.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except WorkbenchError as exc:
        print(f"workbench {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
