"""``ctmap serve``: the REST API and the web map over one twin, under uvicorn."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import guard


def serve(
    twin_dir: Path = typer.Argument(..., help="twin directory (from 'ctmap twin build')"),
    host: str = typer.Option("127.0.0.1", "--host", help="interface to listen on (127.0.0.1 = this machine only)"),
    port: int = typer.Option(8000, "--port", min=0, max=65535, help="TCP port (0: any free port, one worker only)"),
    workers: int = typer.Option(
        1, "--workers", min=1, max=64,
        help="server processes, each holding its own copy of the twin (the kernel spreads connections "
        "over them); more than 1 uses more cores for route requests but turns live updates "
        "(POST /api/twin/events) off",
    ),
    log_level: str = typer.Option("warning", "--log-level", help="uvicorn log level (debug, info, warning, error)"),
    save_updates: bool = typer.Option(
        False, "--save-updates",
        help="write every live update into DIR as a new version (atomically, with its event log); "
        "by default updates live in memory and DIR is left as it was",
    ),
) -> None:
    """Serve the REST API (described by its OpenAPI schema at /openapi.json) and the web map at
    http://HOST:PORT/. The twin is loaded, and the routing grid prepared, once per process at start-up."""
    from ..api import serve as run  # lazy: FastAPI, uvicorn, matplotlib and numba, 1-2 s at import

    extra = f" with {workers} workers (live updates off)" if workers > 1 else ""

    def announce(url: str) -> None:
        typer.echo(f"ctmap: serving {twin_dir} on {url}{extra}; Ctrl-C stops", err=True)

    run(twin_dir, host=host, port=port, workers=workers, log_level=log_level, save_updates=save_updates,
        announce=announce)


def register(app: typer.Typer) -> None:
    app.command("serve")(guard(serve))
