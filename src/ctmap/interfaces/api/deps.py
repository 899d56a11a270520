"""What every endpoint of the REST API shares: the state dependency, the body size limit, the error
handlers (every error is ``{"code", "message"}`` with a 4xx status; only a bug gives a 5xx) and the
error responses the endpoints declare in the OpenAPI schema.
"""

from __future__ import annotations

import json
import logging
from typing import Annotated

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from ...errors import CTMapError, InvalidQuery, TooBig
from .responses import error_response, jsonable
from .schemas import ErrorBody
from .state import ServerState

log = logging.getLogger("ctmap.api")

MAX_BODY_BYTES = 64 * 1024  # largest accepted request body


# ----------------------------------------------------------------------------- the served state
async def get_state(request: Request) -> ServerState:
    """The app's :class:`ServerState` (a dependency; async, so it runs inline, not in a thread)."""
    return request.app.state.ctmap


State = Annotated[ServerState, Depends(get_state)]

# ----------------------------------------------------------------------------- declared errors
ERR = {"model": ErrorBody, "description": "error: {code, message}"}
ERRORS = {400: ERR, 404: ERR, 413: ERR, 422: ERR}


def ok(model) -> dict:
    """The ``responses=`` of an endpoint answering ``model`` (200) or the usual errors."""
    return {200: {"model": model}, **ERRORS}


# ----------------------------------------------------------------------------- body size limit
class BodyLimitMiddleware:
    """ASGI middleware: refuse request bodies over ``max_bytes`` with 413 ``TooBig`` before parsing.

    A declared ``Content-Length`` is checked at once; a body without one (chunked) is read up to the
    limit and then handed on as one piece.
    """

    def __init__(self, app, max_bytes: int = MAX_BODY_BYTES):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        cl = headers.get(b"content-length")
        if cl is not None:
            if not cl.strip().isdigit() or int(cl) > self.max_bytes:
                return await self._refuse(send)
            return await self.app(scope, receive, send)
        if b"chunked" not in headers.get(b"transfer-encoding", b"").lower():
            return await self.app(scope, receive, send)
        chunks, size, more = [], 0, True
        while more:
            msg = await receive()
            if msg["type"] != "http.request":
                return  # the client went away
            chunks.append(msg.get("body", b""))
            size += len(chunks[-1])
            if size > self.max_bytes:
                return await self._refuse(send)
            more = msg.get("more_body", False)
        body, replayed = b"".join(chunks), False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)

    async def _refuse(self, send):
        body = json.dumps(
            {"code": TooBig.code, "message": f"request body is larger than {self.max_bytes} bytes"}
        ).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


# ----------------------------------------------------------------------------- error handlers
_HTTP_CODES = {400: "InvalidQuery", 404: "NotFound", 405: "MethodNotAllowed", 413: "TooBig", 415: "InvalidQuery"}


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors()[:4]:
        loc = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "body"
        parts.append(f"{loc}: {err.get('msg', 'invalid')}")
    more = len(exc.errors()) - len(parts)
    return "; ".join(parts) + (f" (and {more} more)" if more > 0 else "")


def install_error_handlers(app: FastAPI) -> None:
    """Answer every error in the API's one shape: CTMap errors with their code word and status,
    validation errors as 422 ``InvalidQuery``, HTTP errors (404, 405, ...) with a code word, and any
    other exception (a bug, never bad input) as a logged 500 ``InternalError``."""

    @app.exception_handler(CTMapError)
    async def _ctmap_error(request: Request, exc: CTMapError):
        return error_response(exc.code, exc.message, exc.http_status, exc.details or None)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        return error_response(InvalidQuery.code, _validation_message(exc), 422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        code = _HTTP_CODES.get(exc.status_code, "HTTPError")
        msg = exc.detail if isinstance(exc.detail, str) else json.dumps(jsonable(exc.detail))
        if exc.status_code == 404:
            msg = f"no such resource: {request.method} {request.url.path}; the API is described at /openapi.json"
        elif exc.status_code == 405:
            msg = f"{request.method} is not allowed on {request.url.path}; the API is described at /openapi.json"
        resp = error_response(code, msg, exc.status_code)
        resp.headers.update(getattr(exc, "headers", None) or {})  # e.g. Allow on a 405
        return resp

    @app.exception_handler(Exception)
    async def _internal_error(request: Request, exc: Exception):  # a bug, never bad input
        log.exception("internal error on %s %s", request.method, request.url.path)
        return error_response("InternalError", f"internal error ({type(exc).__name__}); see the server log", 500)
