"""``python -m service [serve] [--host H] [--port P]``: run the API with uvicorn.

Defaults come from the environment (``PLANNER_HOST``, ``PLANNER_PORT``, ...; see
``service.settings``); flags override them. Subcommands live in ``COMMANDS`` (``serve`` is
the default; ``hash-key`` is reserved for API-key management).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from pydantic import ValidationError

from .settings import Settings

__all__ = ["COMMANDS", "main"]


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from .app import create_app

    overrides = {k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        print(f"invalid settings:\n{exc}", file=sys.stderr)  # noqa: T201
        return 2
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=args.log_level,
        ws_max_size=settings.max_body_bytes,
        lifespan="on",
    )
    return 0


def _add_serve_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", help="bind address (PLANNER_HOST, default 127.0.0.1)")
    p.add_argument("--port", type=int, help="TCP port (PLANNER_PORT, default 8000)")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])


# name -> (help, add-arguments, run). Another issue adds "hash-key" here.
COMMANDS: dict[
    str,
    tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]],
] = {
    "serve": ("run the HTTP/WebSocket API (the default)", _add_serve_flags, _serve),
}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m service", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command")
    for name, (help_, add, run) in COMMANDS.items():
        p = sub.add_parser(name, help=help_)
        add(p)
        p.set_defaults(run=run)
    if not argv or argv[0] not in COMMANDS and argv[0] not in ("-h", "--help"):
        argv = ["serve", *argv]
    args = parser.parse_args(argv)
    result: int = args.run(args)
    return result


if __name__ == "__main__":
    raise SystemExit(main())
