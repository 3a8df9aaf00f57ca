"""The ``jaxtele`` command line.

Subcommands are registered by the modules that implement them (``register(subparsers)``), so this
file stays small. Every :class:`jaxtele.errors.JaxteleError` becomes a one-line message on stderr
and exit code 2; no traceback reaches the user (set ``JAXTELE_DEBUG=1`` to see one).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# module path -> provides register(subparsers); a missing module simply leaves its command out
_REGISTRARS = (
    "jaxtele.demo",
    "jaxtele.tuning.cli",
    "jaxtele.export.cli",
    "jaxtele.runtime.cli",
)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="jaxtele",
        description="Differentiable kernels for assisted avateering (Darwin-OP) and DMP handover (LWR4+).",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in _REGISTRARS:
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name and (e.name == mod or mod.startswith(e.name + ".")):
                continue  # not built yet
            raise
        m.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from jaxtele.errors import JaxteleError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
        return int(rc or 0)
    except JaxteleError as e:
        if os.environ.get("JAXTELE_DEBUG"):
            raise
        print(f"jaxtele {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jaxtele {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:  # file system / socket problems: one line, no traceback
        if os.environ.get("JAXTELE_DEBUG"):
            raise
        print(f"jaxtele {args.command}: error: {e.strerror or e}: {e.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
