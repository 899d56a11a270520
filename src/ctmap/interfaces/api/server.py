"""The launcher of the REST API: :func:`serve` runs the app under uvicorn, in one process or in several
worker processes, each with its own twin and its own ``SO_REUSEPORT`` socket so that the kernel
balances connections over them. With several workers, live updates go through the twin directory's
version log, which every worker follows (:mod:`ctmap.interfaces.api.follow`).

Server-side limits: idle keep-alive connections close after :data:`KEEP_ALIVE_S`; at most
:data:`MAX_CONNECTIONS` concurrent connections per worker (more are answered 503 by uvicorn); each
request's searches are bounded by the search budget of :mod:`ctmap.interfaces.api.limits`; bodies by
:data:`ctmap.interfaces.api.deps.MAX_BODY_BYTES`.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import signal
import socket
import sys
from pathlib import Path

import uvicorn

from ...errors import CTMapError, InvalidInput, InvalidQuery
from ...twin.model import Twin
from .app import create_app
from .limits import DEFAULT_MAX_SEARCH_CELLS, DEFAULT_RATE, DEFAULT_TIMEOUT_S
from .security import WriteAuth, is_loopback

KEEP_ALIVE_S = 30  # idle keep-alive connections are closed after this many seconds
MAX_CONNECTIONS = 1024  # concurrent connections per worker; uvicorn answers 503 beyond
GRACEFUL_S = 10  # on shutdown, requests in flight get this long to finish


def _listen_socket(host: str, port: int, *, reuse_port: bool) -> socket.socket:
    """A listening TCP socket on ``host:port``; with ``reuse_port`` several processes can each bind one
    (``SO_REUSEPORT``) and the kernel spreads new connections evenly over them."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if reuse_port:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        raise InvalidInput(f"cannot listen on {host}:{port} ({e.strerror}); choose another --port or --host") from None
    sock.listen(2048)
    return sock


def _url(host: str, port: int) -> str:
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


def _uvicorn_config(app, log_level: str):
    return uvicorn.Config(app, log_level=log_level, access_log=False, timeout_keep_alive=KEEP_ALIVE_S,
                          limit_concurrency=MAX_CONNECTIONS, timeout_graceful_shutdown=GRACEFUL_S)


def _steady_malloc() -> None:
    """glibc: a fixed mmap threshold (large arrays are mapped and unmapped, not kept in the heap as
    the dynamic threshold would after the first free) and at most 2 arenas, so that a server making
    and dropping twin versions for hours keeps a steady size. Elsewhere nothing."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    mallopt(-3, 1 << 20)  # M_MMAP_THRESHOLD: 1 MiB
    mallopt(-8, 2)  # M_ARENA_MAX


def _worker(twin_dir: str, host: str, port: int, log_level: str, app_kw: dict) -> None:
    """One server process of :func:`serve` with several workers: its own twin, its own socket."""
    _steady_malloc()
    try:
        sock = _listen_socket(host, port, reuse_port=True)
        app = create_app(twin_dir, shared_log=True, **app_kw)
    except CTMapError as e:  # one line, as everywhere in the CLI
        sys.stderr.write(f"{e}\n")
        sys.exit(2)
    uvicorn.Server(_uvicorn_config(app, log_level)).run(sockets=[sock])


def serve(twin_dir: str | Path, host: str = "127.0.0.1", port: int = 8000, workers: int = 1,
          log_level: str = "warning", save_updates: bool = False, announce=None, *, tokens=(),
          allow_anonymous_writes: bool = False, rate_limit: float = DEFAULT_RATE,
          max_search_cells: int | None = DEFAULT_MAX_SEARCH_CELLS, request_timeout: float | None = DEFAULT_TIMEOUT_S,
          access_log: str | None = None) -> None:
    """Serve the API and the page until interrupted.

    Writes need one of ``tokens`` (:mod:`ctmap.interfaces.api.security`); ``allow_anonymous_writes``
    is refused unless ``host`` is a loopback address. One worker: one process. Several: ``workers``
    processes, each loading the twin and binding its own ``SO_REUSEPORT`` socket, so the kernel
    balances connections (keep-alive clients included) across them; updates are saved into
    ``twin_dir`` and followed by every worker (:mod:`ctmap.interfaces.api.follow`).
    ``announce(url)`` is called once the address is bound (``port=0`` picks a free port).
    """
    if allow_anonymous_writes and not is_loopback(host):
        raise InvalidInput(f"--allow-anonymous-writes is only allowed on a loopback --host (127.0.0.1, ::1), "
                           f"not {host}; give the server a token with --token-file FILE or CTMAP_API_TOKEN")
    WriteAuth(tuple(tokens), anonymous=allow_anonymous_writes)  # refuses tokens and anonymous together
    app_kw = dict(tokens=tuple(tokens), allow_anonymous_writes=allow_anonymous_writes, rate_limit=rate_limit,
                  max_search_cells=max_search_cells, request_timeout=request_timeout, access_log=access_log,
                  workers=workers)
    if workers <= 1:
        _steady_malloc()
        sock = _listen_socket(host, port, reuse_port=False)
        app = create_app(twin_dir, save_updates=save_updates, **app_kw)
        if announce:
            announce(_url(host, sock.getsockname()[1]))
        uvicorn.Server(_uvicorn_config(app, log_level)).run(sockets=[sock])
        return
    if port == 0:
        raise InvalidQuery("several workers need a fixed --port (not 0)")
    Twin.load(twin_dir)  # a clear error here rather than one per worker
    _listen_socket(host, port, reuse_port=True).close()  # the port is free for us
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_worker, args=(str(twin_dir), host, port, log_level, app_kw),
                         name=f"ctmap-worker-{i}") for i in range(workers)]
    for p in procs:
        p.start()
    if announce:
        announce(_url(host, port))

    def stop(signum, frame):
        for p in procs:
            if p.is_alive():
                p.terminate()

    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        while all(p.is_alive() for p in procs):
            procs[0].join(timeout=0.5)
    finally:
        stop(None, None)
        for p in procs:
            p.join(timeout=30)
        for sig, handler in old.items():
            signal.signal(sig, handler)
    codes = [p.exitcode for p in procs]
    if any(c not in (0, -signal.SIGTERM, None) for c in codes):
        raise InvalidInput(f"a server worker stopped unexpectedly (exit codes {codes}); see the messages above")
