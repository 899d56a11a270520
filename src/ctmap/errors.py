"""Typed errors shared by every layer of CTMap.

Every error carries a stable ``code`` word (``OutOfBounds``, ``InsideBuilding``, ``NoRoute``,
``NotUnderstood``, ``InvalidQuery``, ``TooBig``, ``InvalidTwin``, ``InvalidEvent``, ``Unauthorized``,
``WritesDisabled``, ``RateLimited``, ``TooExpensive``, ...). The CLI prints
``<code>: <message>`` on one line of stderr and exits with status 2; the REST API answers 4xx with
``{"code": ..., "message": ...}``. Messages say what is wrong and what to do about it.
"""

from __future__ import annotations


class CTMapError(Exception):
    """Base class of all CTMap errors: ``code`` is a stable word, ``message`` a human sentence."""

    code = "CTMapError"
    http_status = 400

    def __init__(self, message: str, **details):
        super().__init__(message)
        self.message = message
        self.details = details

    def to_dict(self) -> dict:
        out = {"code": self.code, "message": self.message}
        if self.details:
            out["details"] = self.details
        return out

    def __str__(self) -> str:  # one line: "Code: message"
        return f"{self.code}: {self.message}"


class InvalidQuery(CTMapError):
    """A request is malformed: wrong types, unknown objective, values out of range."""

    code = "InvalidQuery"
    http_status = 422


class OutOfBounds(CTMapError):
    """A point lies outside the map window."""

    code = "OutOfBounds"


class InsideBuilding(CTMapError):
    """A point lies on a non-walkable cell (inside a building or an obstacle)."""

    code = "InsideBuilding"


class NoRoute(CTMapError):
    """No walkable route joins the two points."""

    code = "NoRoute"
    http_status = 404


class NoSegment(CTMapError):
    """A point is farther than the snap radius from every street of the network (network mode)."""

    code = "NoSegment"
    http_status = 422


class NoNetwork(CTMapError):
    """Network mode was asked of a twin without a street network (a scene, GeoJSON footprints)."""

    code = "NoNetwork"
    http_status = 422


class NotUnderstood(CTMapError):
    """A natural-language query could not be turned into a complete route request."""

    code = "NotUnderstood"
    http_status = 422


class TooBig(CTMapError):
    """A request exceeds a size limit."""

    code = "TooBig"
    http_status = 413


class InvalidTwin(CTMapError):
    """A twin directory is missing, corrupt, or of an unsupported format version."""

    code = "InvalidTwin"


class InvalidInput(CTMapError):
    """An input file or option of a build is unusable (missing file, bad window, bad frequency...)."""

    code = "InvalidInput"


class InvalidEvent(CTMapError):
    """A live-update event is malformed or refers to something that does not exist."""

    code = "InvalidEvent"


class MissingDependency(CTMapError):
    """A system dependency (for example libLLVM for Dr.Jit on CPU) is missing."""

    code = "MissingDependency"
    http_status = 503


class ProviderError(CTMapError):
    """An external model provider (LLM endpoint, fine-tuning service) failed."""

    code = "ProviderError"
    http_status = 502


class ClusterUnavailable(CTMapError):
    """The distributed engine (a Dask scheduler given by address) cannot be reached."""

    code = "ClusterUnavailable"
    http_status = 503


class Unauthorized(CTMapError):
    """A write request carries no valid credentials (missing, malformed or wrong bearer token)."""

    code = "Unauthorized"
    http_status = 401


class WritesDisabled(CTMapError):
    """The server takes no writes: no API token is configured (and anonymous writes are not allowed)."""

    code = "WritesDisabled"
    http_status = 403


class RateLimited(CTMapError):
    """A client sent more requests than the server's per-client rate allows."""

    code = "RateLimited"
    http_status = 429


class TooExpensive(CTMapError):
    """A request would cost more than the server's per-request budget (cells searched, wall time)."""

    code = "TooExpensive"
    http_status = 422
