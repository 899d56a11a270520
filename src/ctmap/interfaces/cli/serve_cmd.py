"""``ctmap serve``: the REST API and the web map over one twin, under uvicorn."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import guard

DEFAULT_RATE = 20.0  # = ctmap.interfaces.api.limits.DEFAULT_RATE (not imported: the API is imported lazily)


def serve(
    twin_dir: Path = typer.Argument(..., help="twin directory (from 'ctmap twin build')"),
    host: str = typer.Option("127.0.0.1", "--host", help="interface to listen on (127.0.0.1 = this machine only)"),
    port: int = typer.Option(8000, "--port", min=0, max=65535, help="TCP port (0: any free port, one worker only)"),
    workers: int = typer.Option(
        1, "--workers", min=1, max=64,
        help="server processes, each holding its own copy of the twin (the kernel spreads connections "
        "over them); with more than 1, live updates are saved into DIR's version log, which every "
        "worker follows (a new version is served by all within about 0.5 s plus its loading time)",
    ),
    log_level: str = typer.Option("warning", "--log-level", help="uvicorn log level (debug, info, warning, error)"),
    save_updates: bool = typer.Option(
        False, "--save-updates",
        help="write every live update into DIR as a new version (atomically, with its event log); "
        "by default (one worker) updates live in memory and DIR is left as it was",
    ),
    token_file: Optional[Path] = typer.Option(
        None, "--token-file",
        help="file of write tokens, one per line (also: the environment variable CTMAP_API_TOKEN); writes "
        "(POST /api/twin/events, /api/twin/rollback) need 'Authorization: Bearer TOKEN'. Without any token "
        "writes are refused (403 WritesDisabled)",
    ),
    allow_anonymous_writes: bool = typer.Option(
        False, "--allow-anonymous-writes",
        help="take writes without a token; only on a loopback --host (127.0.0.1, ::1)",
    ),
    rate_limit: float = typer.Option(
        DEFAULT_RATE, "--rate-limit", min=0.0,
        help="requests per second per client (by token, else address; bursts of twice as many); over it, "
        "429 RateLimited with Retry-After; 0 turns it off",
    ),
    max_search_cells: int = typer.Option(
        20_000_000, "--max-search-cells", min=0,
        help="per-request search budget: walkable cells x searches a request may run (a compare runs one "
        "per objective); over it, 422 TooExpensive; 0 turns it off",
    ),
    request_timeout: float = typer.Option(
        30.0, "--request-timeout", min=0.0,
        help="per-request wall-time budget of a route search, seconds; past it, 422 TooExpensive; 0: off",
    ),
    access_log: Optional[str] = typer.Option(
        None, "--access-log",
        help="append a JSON-lines access log here ('-': stderr): request id, route, status, latency, twin version",
    ),
) -> None:
    """Serve the REST API (described by its OpenAPI schema at /openapi.json) and the web map at
    http://HOST:PORT/. The twin is loaded, and the routing grid prepared, once per process at start-up.
    Reads are open to anyone who can reach HOST; writes need a token."""
    from ..api import serve as run  # lazy: FastAPI, uvicorn, matplotlib and numba, 1-2 s at import
    from ..api.security import load_tokens

    tokens = load_tokens(token_file)
    extra = f" with {workers} workers" if workers > 1 else ""
    writes = ("writes need a token" if tokens else "anonymous writes (loopback only)" if allow_anonymous_writes
              else "writes disabled (no --token-file / CTMAP_API_TOKEN)")

    def announce(url: str) -> None:
        typer.echo(f"ctmap: serving {twin_dir} on {url}{extra}; {writes}; Ctrl-C stops", err=True)

    run(twin_dir, host=host, port=port, workers=workers, log_level=log_level, save_updates=save_updates,
        announce=announce, tokens=tokens, allow_anonymous_writes=allow_anonymous_writes, rate_limit=rate_limit,
        max_search_cells=max_search_cells or None, request_timeout=request_timeout or None, access_log=access_log)


def register(app: typer.Typer) -> None:
    app.command("serve")(guard(serve))
