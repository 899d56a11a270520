"""Shared pieces of the CLI: error guard, point parsing, JSON output."""

from __future__ import annotations

import functools
import json
import sys

import typer

from ...errors import CTMapError, InvalidQuery
from ...jsonutil import json_default


def guard(fn):
    """Run a command; turn CTMapError (and bad-input OS errors) into one stderr line and exit 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except CTMapError as e:
            typer.echo(str(e), err=True)
            raise typer.Exit(2)
        except KeyboardInterrupt:
            typer.echo("Interrupted: nothing half-written was kept.", err=True)
            raise typer.Exit(130)

    return wrapper


def parse_point(text: str, what: str = "point") -> tuple[float, float]:
    """Parse 'X,Y' (metres) into a float pair, or raise InvalidQuery."""
    try:
        parts = [float(p) for p in text.replace(" ", "").strip("()[]").split(",")]
    except ValueError:
        parts = []
    if len(parts) != 2:
        raise InvalidQuery(f"{what} '{text}' is not 'X,Y' in metres (for example --from 40,60)")
    return parts[0], parts[1]


def echo_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, default=json_default) + "\n")
