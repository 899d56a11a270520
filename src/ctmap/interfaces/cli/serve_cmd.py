"""``ctmap serve``: the REST API and the web map over one twin, under uvicorn."""

from __future__ import annotations

import os
from pathlib import Path

import typer

from .common import guard


def serve(
    twin_dir: Path = typer.Argument(..., help="twin directory (from 'ctmap twin build')"),
    host: str = typer.Option("127.0.0.1", "--host", help="interface to listen on (127.0.0.1 = this machine only)"),
    port: int = typer.Option(8000, "--port", min=1, max=65535, help="TCP port"),
    workers: int = typer.Option(
        1, "--workers", min=1, max=64,
        help="server processes, each holding its own copy of the twin; more than 1 uses more cores for "
        "route requests but turns live updates (POST /api/twin/events) off",
    ),
    log_level: str = typer.Option("warning", "--log-level", help="uvicorn log level (debug, info, warning, error)"),
) -> None:
    """Serve the REST API (OpenAPI schema at /openapi.json) and the web map at http://HOST:PORT/.

    The twin is loaded, and the routing grid prepared, once per process at start-up.
    """
    import uvicorn

    from ...twin.model import Twin
    from ..api import LIVE_UPDATES_ENV, TWIN_DIR_ENV, create_app

    if workers == 1:
        app = create_app(twin_dir)
        typer.echo(f"ctmap: serving {twin_dir} on http://{host}:{port}/ (Ctrl-C stops)", err=True)
        uvicorn.run(app, host=host, port=port, log_level=log_level, access_log=False)
        return
    Twin.load(twin_dir)  # a clear error now rather than in every worker
    os.environ[TWIN_DIR_ENV] = str(Path(twin_dir).resolve())
    os.environ[LIVE_UPDATES_ENV] = "0"
    typer.echo(f"ctmap: serving {twin_dir} on http://{host}:{port}/ with {workers} workers "
               "(live updates off; Ctrl-C stops)", err=True)
    uvicorn.run("ctmap.interfaces.api:app_from_env", factory=True, host=host, port=port, workers=workers,
                log_level=log_level, access_log=False)


def register(app: typer.Typer) -> None:
    app.command("serve")(guard(serve))
