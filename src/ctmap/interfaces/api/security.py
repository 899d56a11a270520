"""Credentials for writes: which requests change the twin, who may send them, and how the OpenAPI
schema says so.

Reads stay open. A write (:data:`WRITE_ROUTES`: live-update events and rollback) needs
``Authorization: Bearer TOKEN`` with one of the server's tokens (``ctmap serve --token-file FILE``, one
token per line, or the environment variable ``CTMAP_API_TOKEN``). Tokens are compared in constant
time (:func:`hmac.compare_digest`, against every configured token) and never logged. A missing,
malformed or wrong token is 401 ``Unauthorized``; with no token configured every write is 403
``WritesDisabled``, unless anonymous writes were asked for explicitly (``--allow-anonymous-writes``,
which :func:`ctmap.interfaces.api.serve` accepts on a loopback address only).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import InvalidInput, Unauthorized, WritesDisabled

TOKEN_ENV = "CTMAP_API_TOKEN"
# (method, path) of every endpoint that changes the twin; tests/test_api_auth.py checks that every
# other POST route is a read (route, compare, ask), so a new write endpoint cannot be left open
WRITE_ROUTES = frozenset({("POST", "/api/twin/events"), ("POST", "/api/twin/rollback")})
SCHEME = "bearerAuth"
MIN_TOKEN_CHARS = 16


def load_tokens(token_file: str | Path | None = None, *, env: dict | None = None) -> tuple[str, ...]:
    """The write tokens: the lines of ``token_file`` (blank lines and ``#`` comments skipped) and
    ``CTMAP_API_TOKEN``. A token shorter than 16 characters or with spaces is refused (InvalidInput)."""
    env = os.environ if env is None else env
    tokens: list[str] = []
    if token_file is not None:
        p = Path(token_file)
        if not p.is_file():
            raise InvalidInput(f"token file '{p}' does not exist; write one token per line into it")
        for n, line in enumerate(p.read_text().splitlines(), 1):
            line = line.strip()
            if line and not line.startswith("#"):
                tokens.append(_check(line, f"{p}:{n}"))
        if not tokens:
            raise InvalidInput(f"token file '{p}' holds no token; write one token per line into it")
    if env.get(TOKEN_ENV, "").strip():
        tokens.append(_check(env[TOKEN_ENV].strip(), TOKEN_ENV))
    return tuple(dict.fromkeys(tokens))


def _check(token: str, where: str) -> str:
    if len(token) < MIN_TOKEN_CHARS or any(ch.isspace() for ch in token) or not token.isprintable():
        raise InvalidInput(f"the token in {where} must be at least {MIN_TOKEN_CHARS} printable characters "
                           "without spaces (e.g. from 'python -c \"import secrets; print(secrets.token_urlsafe())\"')")
    return token


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a --host value) only accepts connections from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class WriteAuth:
    """Who may write: ``tokens`` (any of them), or anyone when ``anonymous`` (explicitly allowed)."""

    tokens: tuple[str, ...] = ()
    anonymous: bool = False
    _digests: tuple[bytes, ...] = field(default=(), repr=False)

    def __post_init__(self):
        object.__setattr__(self, "_digests", tuple(_digest(t) for t in self.tokens))
        if self.tokens and self.anonymous:
            raise InvalidInput("give either write tokens or --allow-anonymous-writes, not both")

    @property
    def writes_enabled(self) -> bool:
        return bool(self.tokens) or self.anonymous

    @property
    def mode(self) -> str:
        """``token``, ``anonymous`` or ``off`` (what /api/health reports)."""
        return "token" if self.tokens else "anonymous" if self.anonymous else "off"

    def valid(self, authorization: str | None) -> str | None:
        """The key of the token in an ``Authorization`` header value, or None when it is not valid."""
        token = bearer(authorization)
        if token is None or not self._digests:
            return None
        d = _digest(token)
        ok = False
        for ref in self._digests:  # every token compared, in constant time: no early exit
            ok |= hmac.compare_digest(d, ref)
        return "token:" + d.hex()[:16] if ok else None

    def check(self, authorization: str | None) -> str | None:
        """Refuse a write that may not be made (Unauthorized / WritesDisabled); returns the token's
        key (for the rate limit), or None for an anonymous write."""
        if self.anonymous:
            return None
        if not self.tokens:
            raise WritesDisabled(
                "this server takes no writes: no API token is configured; restart it with "
                "'ctmap serve DIR --token-file FILE' (one token per line) or with CTMAP_API_TOKEN set, and send "
                "'Authorization: Bearer TOKEN' (or, on 127.0.0.1 only, --allow-anonymous-writes)")
        key = self.valid(authorization)
        if key is not None:
            return key
        if not authorization:
            raise Unauthorized("this request changes the twin and needs 'Authorization: Bearer TOKEN' "
                               "with one of the server's tokens")
        if bearer(authorization) is None:
            raise Unauthorized("malformed Authorization header: expected 'Bearer TOKEN'")
        raise Unauthorized("the bearer token is not one of this server's tokens")


def _digest(token: str) -> bytes:
    return hashlib.sha256(token.encode()).digest()


def bearer(authorization: str | None) -> str | None:
    """The token of an ``Authorization: Bearer TOKEN`` value, or None when it is missing or malformed."""
    if not authorization:
        return None
    scheme, _, token = authorization.strip().partition(" ")
    token = token.strip()
    if scheme.lower() != "bearer" or not token or " " in token:
        return None
    return token


def declare_security(schema: dict) -> dict:
    """Add the bearer scheme to an OpenAPI ``schema`` and require it on :data:`WRITE_ROUTES`
    (with their 401 and 403 answers)."""
    comps = schema.setdefault("components", {})
    comps.setdefault("securitySchemes", {})[SCHEME] = {
        "type": "http", "scheme": "bearer",
        "description": "a token of 'ctmap serve --token-file FILE' (or CTMAP_API_TOKEN); needed by writes only",
    }
    err = {"content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}}
    for method, path in WRITE_ROUTES:
        op = schema.get("paths", {}).get(path, {}).get(method.lower())
        if op is None:
            continue
        op["security"] = [{SCHEME: []}]
        op.setdefault("responses", {})["401"] = {"description": "Unauthorized: missing, malformed or wrong token", **err}
        op["responses"]["403"] = {"description": "WritesDisabled: the server has no token configured", **err}
        op["responses"]["429"] = {"description": "RateLimited: too many requests (see Retry-After)", **err}
    return schema
