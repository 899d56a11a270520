"""The ``ctmap`` command: a thin Typer layer over the Python API.

Each command group lives in its own module and registers itself on :data:`app`. Every command runs
through :func:`ctmap.interfaces.cli.common.guard`, so a :class:`ctmap.errors.CTMapError` becomes one line
``Code: message`` on stderr and exit status 2 (never a traceback).
"""

from __future__ import annotations

import typer

from ..._version import __version__
from . import model_cmd, reproduce_cmd, route_cmd, semantic_cmd, serve_cmd, twin_cmd

app = typer.Typer(
    name="ctmap",
    help="Connectivity-aware navigation over a ray-traced radio digital twin. Units: metres in the local "
    "frame (x east, y north, origin at the south-west corner of the map), dBm for power, Hz for frequency.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.command("version")
def version() -> None:
    """Print the CTMap version."""
    typer.echo(__version__)


# the command modules, each with register(app), in the order of `ctmap --help`
for _mod in (twin_cmd, route_cmd, semantic_cmd, model_cmd, serve_cmd, reproduce_cmd):
    _mod.register(app)


def main() -> None:
    app()
