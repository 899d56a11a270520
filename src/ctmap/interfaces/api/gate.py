"""The request middleware (outermost): per request it pins the twin snapshot, applies the rate limit
and the write credentials before the body is read, stamps the answer and writes the access-log line.

Every answer carries ``X-CTMap-Twin-Version`` (the version it was computed on: the snapshot pinned at
the request's start, or the version a write made), ``X-CTMap-Worker`` (the process id) and
``X-Request-ID``. A write (:data:`ctmap.interfaces.api.security.WRITE_ROUTES`) without valid
credentials is refused here, before its body is read or validated.
"""

from __future__ import annotations

import os
import time
import uuid

from ...errors import CTMapError, RateLimited
from .limits import RateLimiter, retry_after
from .responses import error_response
from .security import WRITE_ROUTES
from .state import pin_request, unpin_request

UNCOUNTED = ("/api/health",)  # never rate-limited (monitoring); neither is anything outside /api/


class RequestGate:
    """ASGI middleware over the app: see the module docstring. Reads ``app.state.ctmap`` (the
    :class:`~ctmap.interfaces.api.state.ServerState`, with ``auth``, ``limiter`` and ``access_log``)."""

    def __init__(self, app, state):
        self.app, self.state = app, state
        self.pid = str(os.getpid()).encode()

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        state = self.state
        t0 = time.perf_counter()
        rid = uuid.uuid4().hex[:16]
        pin, token = pin_request(state)
        status = [500]
        extra = []

        async def stamped(msg):
            if msg["type"] == "http.response.start":
                status[0] = msg["status"]
                headers = list(msg.get("headers", []))
                have = {k.lower() for k, _ in headers}
                for k, v in (*extra, (b"x-ctmap-twin-version", str(pin.twin.version).encode()),
                             (b"x-ctmap-worker", self.pid), (b"x-request-id", rid.encode())):
                    if k not in have:  # an endpoint's own (e.g. the heat map's version) is kept
                        headers.append((k, v))
                msg["headers"] = headers
            await send(msg)

        try:
            refused = self._refuse(scope, extra)
            if refused is not None:
                await refused(scope, receive, stamped)
            else:
                await self.app(scope, receive, stamped)
        finally:
            unpin_request(token)
            if state.access_log is not None:
                route = scope.get("route")
                client = scope.get("client")
                state.access_log.write(
                    request_id=rid, worker=os.getpid(), client=client[0] if client else None,
                    method=scope["method"], route=getattr(route, "path", None) or scope["path"], status=status[0],
                    latency_ms=round((time.perf_counter() - t0) * 1000, 3), twin_version=pin.twin.version)

    def _refuse(self, scope, extra):
        """The error answer of a request refused before it runs (rate, credentials), else None."""
        state = self.state
        path, method = scope["path"], scope["method"]
        auth_header = None
        for k, v in scope.get("headers") or ():
            if k == b"authorization":
                auth_header = v.decode("latin-1")
                break
        limiter: RateLimiter | None = state.limiter
        try:
            if limiter is not None and path.startswith("/api/") and path not in UNCOUNTED:
                client = scope.get("client")
                key = state.auth.valid(auth_header) or f"addr:{client[0] if client else '-'}"
                wait = limiter.take(key)
                if wait is not None:
                    extra.append((b"retry-after", retry_after(wait).encode()))
                    raise RateLimited(f"more than {limiter.rate * state.workers:g} requests per second from this "
                                      f"client; retry after {retry_after(wait)} s (the Retry-After header)")
            if (method, path) in WRITE_ROUTES:
                state.auth.check(auth_header)
        except CTMapError as e:
            if e.http_status == 401:
                extra.append((b"www-authenticate", b'Bearer realm="ctmap"'))
            return error_response(e.code, e.message, e.http_status)
        return None
