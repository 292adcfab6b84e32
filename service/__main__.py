"""python -m service [serve] [--host H] [--port P]: run the API with uvicorn.

Defaults come from the environment (``PLANNER_HOST``, ``PLANNER_PORT``, ...; see
``service.settings``); flags override them. Subcommands live in ``COMMANDS``: ``serve`` (the
default) and ``hash-key`` (``python -m service hash-key --tenant a`` reads a key from stdin
and prints a ``PLANNER_API_KEYS`` entry). Without API keys the server binds only to
loopback unless ``PLANNER_ALLOW_OPEN=true`` (exit status 2 otherwise).
"""

from __future__ import annotations

import argparse
import difflib
import logging
import os
import socket
import sys
from collections.abc import Callable, Mapping, Sequence

from pydantic import ValidationError

from . import logs
from .auth import add_hash_key_arguments, check_exposure, parse_api_keys, run_hash_key
from .settings import Settings

__all__ = ["COMMANDS", "main", "unknown_settings"]


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from .app import create_app

    overrides = {k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        # Without the input values: a misplaced plain-text key must not reach the logs.
        lines = [
            f"  PLANNER_{'_'.join(map(str, e['loc'])).upper()}: {e['msg']}"
            for e in exc.errors(include_input=False, include_url=False)
        ]
        print("invalid settings:", *lines, sep="\n", file=sys.stderr)  # noqa: T201
        return 2
    try:
        check_exposure(settings.host, parse_api_keys(settings.api_keys), settings.allow_open)
    except ValueError as exc:
        print(exc, file=sys.stderr)  # noqa: T201
        return 2
    try:
        socket.getaddrinfo(settings.host, settings.port, type=socket.SOCK_STREAM)
    except OSError as exc:  # else uvicorn's bind prints a 60-line traceback
        print(f"cannot bind {settings.host!r}: {exc}", file=sys.stderr)  # noqa: T201
        return 2
    logs.configure(settings.log_format, args.log_level)
    for name, hint in unknown_settings(os.environ):
        logging.getLogger("service").warning(
            "%s is not a setting and is ignored%s", name, f" (did you mean {hint}?)" if hint else ""
        )
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=args.log_level,
        log_config=None,  # logs.configure's handler formats uvicorn's records too
        access_log=False,  # RequestLog writes one richer line per request
        # Twice the body limit: a message over the limit but under this gets a TooBig
        # error and the socket stays open; uvicorn closes it (1009) only past this.
        ws_max_size=2 * settings.max_body_bytes,
        lifespan="on",
        timeout_graceful_shutdown=settings.shutdown_timeout_s,
    )
    return 0


# Not settings, but the project's own: scripts/_env.sh reads it.
_NOT_SETTINGS = frozenset({"venv"})


def unknown_settings(environ: Mapping[str, str]) -> list[tuple[str, str | None]]:
    """The ``PLANNER_*`` names in ``environ`` that are no setting, each with the setting it
    is probably a typo of: PLANNER_STORE_ULR ran each replica on its own memory store.
    Names are compared in lower case, as pydantic-settings reads them."""
    known = [name.lower() for name in Settings.model_fields]

    def guess(rest: str) -> str | None:  # compared without the prefix every name shares
        close = difflib.get_close_matches(rest, known, n=1, cutoff=0.75)
        return f"PLANNER_{close[0].upper()}" if close else None

    return [
        (name, guess(name[8:].lower()))
        for name in sorted(environ)
        if name.lower().startswith("planner_")
        and name[8:].lower() not in known
        and name[8:].lower() not in _NOT_SETTINGS
    ]


def _add_serve_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", help="bind address (PLANNER_HOST, default 127.0.0.1)")
    p.add_argument("--port", type=int, help="TCP port (PLANNER_PORT, default 8000)")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])


# name -> (help, add-arguments, run)
COMMANDS: dict[
    str,
    tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]],
] = {
    "serve": ("run the HTTP/WebSocket API (the default)", _add_serve_flags, _serve),
    "hash-key": (
        "print the sha256 of an API key for PLANNER_API_KEYS",
        add_hash_key_arguments,
        run_hash_key,
    ),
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
