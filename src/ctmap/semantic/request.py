"""RouteRequest: what a query asks for, in the planner's terms (metres, objective, options)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import InvalidQuery

#: objectives of :mod:`ctmap.routing` (kept here too so the semantic layer validates without it)
OBJECTIVES = ("shortest", "paper", "inverse-signal", "widest", "coverage", "balanced")
DEFAULT_OBJECTIVE = "inverse-signal"
DEFAULT_THRESHOLD_DBM = -100.0
MAX_VIA = 8
MAX_AVOID = 8


@dataclass
class RouteRequest:
    """A complete route request.

    - ``start``, ``end``: (x, y) in metres, local frame.
    - ``objective``: one of :data:`OBJECTIVES`.
    - ``threshold_dbm``: signal threshold T in dBm for the ``coverage`` objective (None = default -100).
    - ``max_detour``: largest allowed extra length as a fraction of the shortest route (0.2 = 20 %
      longer), or None.
    - ``landmarks``: role (``"start"``/``"end"``) -> landmark name, for endpoints given by name.
    - ``via``: points (x, y) in metres the route must pass through, in order (empty: none).
    - ``avoid``: areas the route must not enter, each ``{"name", "polygon"}`` with the polygon a list
      of (x, y) vertices in metres (empty: none).
    - ``mode``: ``"network"`` when the words ask to keep to the streets ("along the streets"),
      ``"grid"`` for any walkable cell, None: the planner's default for ``ask`` (the grid, the
      paper's setting).
    - ``assumed``: notes about defaults the reader filled in (not part of equality or the JSON).
    """

    start: tuple[float, float]
    end: tuple[float, float]
    objective: str = DEFAULT_OBJECTIVE
    threshold_dbm: float | None = None
    max_detour: float | None = None
    landmarks: dict[str, str] = field(default_factory=dict)
    via: list = field(default_factory=list)
    avoid: list = field(default_factory=list)
    mode: str | None = None
    assumed: list[str] = field(default_factory=list, compare=False, repr=False)

    def __post_init__(self):
        self.start = _point(self.start, "start")
        self.end = _point(self.end, "end")
        if self.objective not in OBJECTIVES:
            raise InvalidQuery(f"unknown objective '{self.objective}'; choose one of {', '.join(OBJECTIVES)}")
        if self.threshold_dbm is not None:
            t = float(self.threshold_dbm)
            if not math.isfinite(t) or not -200.0 <= t <= 30.0:
                raise InvalidQuery(f"threshold {self.threshold_dbm} dBm is not a plausible received power "
                                   "(expected a negative dBm value such as -90)")
            self.threshold_dbm = t
        if self.max_detour is not None:
            d = float(self.max_detour)
            if not math.isfinite(d) or not 0.0 <= d <= 10.0:
                raise InvalidQuery(f"max_detour {self.max_detour} must be a fraction between 0 and 10 "
                                   "(0.2 = at most 20% longer than the shortest route)")
            self.max_detour = d
        self.landmarks = {str(k): str(v) for k, v in dict(self.landmarks or {}).items()}
        bad = set(self.landmarks) - {"start", "end"}
        if bad:
            raise InvalidQuery(f"landmark roles must be 'start' or 'end', not {sorted(bad)}")
        if not isinstance(self.via, (list, tuple)) or not isinstance(self.avoid, (list, tuple)):
            raise InvalidQuery("'via' must be a list of [x, y] points and 'avoid' a list of {name, polygon}")
        if len(self.via) > MAX_VIA or len(self.avoid) > MAX_AVOID:
            raise InvalidQuery(f"at most {MAX_VIA} via points and {MAX_AVOID} avoid areas")
        self.via = [_point(p, f"via point {k + 1}") for k, p in enumerate(self.via)]
        self.avoid = [_area(a, k) for k, a in enumerate(self.avoid)]
        if self.mode not in (None, "grid", "network"):
            raise InvalidQuery(f"mode must be 'network' (along the streets) or 'grid', not {self.mode!r}")

    def to_dict(self) -> dict:
        """The ``request`` object of ``ctmap ask --json``."""
        return {
            "start": [float(self.start[0]), float(self.start[1])],
            "end": [float(self.end[0]), float(self.end[1])],
            "objective": self.objective,
            "threshold_dbm": self.threshold_dbm,
            "max_detour": self.max_detour,
            "landmarks": dict(self.landmarks),
            "via": [[float(x), float(y)] for x, y in self.via],
            "avoid": [{"name": a["name"], "polygon": [[float(x), float(y)] for x, y in a["polygon"]]} for a in self.avoid],
            "mode": self.mode,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "RouteRequest":
        """Build (and validate) a request from its JSON form; raise InvalidQuery on bad input."""
        if not isinstance(d, dict):
            raise InvalidQuery("a route request must be a JSON object")
        unknown = set(d) - {"start", "end", "objective", "threshold_dbm", "max_detour", "landmarks", "via", "avoid",
                          "mode"}
        if unknown:
            raise InvalidQuery(f"unknown route request fields {sorted(unknown)}")
        if "start" not in d or "end" not in d:
            raise InvalidQuery("a route request needs 'start' and 'end' as [x, y] in metres")
        return cls(start=d["start"], end=d["end"], objective=d.get("objective") or DEFAULT_OBJECTIVE,
                   threshold_dbm=d.get("threshold_dbm"), max_detour=d.get("max_detour"),
                   landmarks=d.get("landmarks") or {}, via=d.get("via") or [], avoid=d.get("avoid") or [],
                   mode=d.get("mode"))

    def route_options(self) -> dict:
        """Keyword options for :meth:`ctmap.routing.Grid.route` implied by this request."""
        opts: dict = {}
        if self.threshold_dbm is not None:
            opts["threshold_dbm"] = self.threshold_dbm
        if self.max_detour is not None:
            opts["max_detour"] = self.max_detour
        return opts


def _point(p, what: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in p)
    except (TypeError, ValueError):
        raise InvalidQuery(f"{what} must be [x, y] in metres, got {p!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InvalidQuery(f"{what} must be finite metres, got {p!r}")
    return (x, y)


def _area(a, k: int) -> dict:
    if not isinstance(a, dict) or "polygon" not in a:
        raise InvalidQuery(f"avoid area {k + 1} must be an object {{name, polygon}} with the polygon as [[x, y], ...] in metres")
    try:
        poly = [_point(p, f"avoid area {k + 1} vertex") for p in a["polygon"]]
    except TypeError:
        raise InvalidQuery(f"avoid area {k + 1}: the polygon must be a list of [x, y] vertices in metres") from None
    if len(poly) < 3:
        raise InvalidQuery(f"avoid area {k + 1}: a polygon needs at least 3 vertices, got {len(poly)}")
    return {"name": str(a.get("name") or f"area {k + 1}"), "polygon": poly}
