"""Network-mode routes: planning with via points, avoid areas and alternatives; the route object.

:func:`plan` answers one request on a :class:`ctmap.routing.network.Network`; :func:`alternatives`
returns up to K distinct routes. The rule for alternatives (documented, deterministic): after each
route found, the primary weight of every edge it uses is multiplied by ``1 + ALT_PENALTY``; the next
search runs on the penalised weights; a candidate is kept when at most ``ALT_MAX_OVERLAP`` of its
length runs along edges of a route already kept; at most ``ALT_TRIES_PER_ROUTE * K`` searches are
run. Each kept route is reported with its true (unpenalised) cost and statistics, best first as
found. Alternatives exist for the additive objectives (``shortest``, ``inverse-signal``,
``balanced``, ``coverage``).
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidQuery, NoRoute
from .instructions import instructions
from .network import ADDITIVE, Network, check_network_options
from .stats import sample_stats

ALT_PENALTY = 0.5
ALT_MAX_OVERLAP = 0.6
ALT_TRIES_PER_ROUTE = 4


class NetworkRoute:
    """A route along the street network: ``parts`` ``[(edge, t_from, t_to), ...]``, its polyline
    ``path_m`` (metres, local frame), ``cost`` under ``objective``, ``stats`` (the keys of
    :data:`ctmap.routing.stats.STAT_KEYS`, per metre), ``snap`` (how far start and end moved onto a
    street, metres), ``instructions`` and ``twin_version``; ``mode`` is ``"network"``."""

    mode = "network"

    def __init__(self, network: Network, objective: str, parts: list, cost: float, *, snap: dict,
                 options: dict | None = None, info: dict | None = None, path_m=None):
        self.network = network
        self.grid = network.grid
        self.objective = objective
        self._parts = parts if callable(parts) else list(parts)  # a callable: built on first use
        self.cost = float(cost)
        self.snap = dict(snap)
        self.options = dict(options or {})
        self.info = dict(info or {})
        self.twin_version = network.version
        self._path = None if path_m is None else np.asarray(path_m)
        self._pieces = None
        self.reference = None  # a callable giving the shortest route between the same points (stats)
        self._stats = None
        self._steps = None

    @property
    def parts(self) -> list:
        """``[(edge, t_from, t_to), ...]`` in walking order."""
        if callable(self._parts):
            self._parts = self._parts()
        return self._parts

    @property
    def path_m(self) -> np.ndarray:
        """The polyline ``[M, 2]`` (metres, local frame), built on first use."""
        if self._path is None:
            self._path = self.network.parts_path(self.parts)
        return self._path

    @property
    def _samples(self):
        if self._pieces is None:
            self._pieces = self.network.part_pieces(self.parts)
        return self._pieces

    @property
    def threshold_dbm(self) -> float:
        return float(self.options.get("threshold_dbm", -100.0))

    @property
    def stats(self) -> dict:
        if self._stats is None:
            _, cells, lens = self._samples
            ref = self.info.get("reference_cum_mw")
            if ref is None and self.reference is not None:
                ref = self.reference().stats["cum_power_mw"]
            self._stats = sample_stats(self.grid, cells, lens, threshold_dbm=self.threshold_dbm,
                                       reference_cum_mw=ref)
        return self._stats

    @property
    def length_m(self) -> float:
        return float(self.stats["length_m"])

    @property
    def instructions(self) -> list:
        if self._steps is None:
            idx, cells, lens = self._samples
            self._steps = instructions(self.network, self.parts, idx, cells, lens, self.grid.rss_dbm,
                                       threshold_dbm=self.threshold_dbm)
        return self._steps

    @property
    def rss_dbm(self) -> np.ndarray | None:
        """Signal (dBm) at each point of :attr:`path_m` (the cell under it)."""
        if self.grid.rss_dbm is None:
            return None
        c = self.grid.cell_size
        ix = np.clip((self.path_m[:, 0] // c).astype(np.int64), 0, self.grid.nx - 1)
        iy = np.clip((self.path_m[:, 1] // c).astype(np.int64), 0, self.grid.ny - 1)
        return self.grid.rss_dbm[iy, ix].astype(np.float64)

    def profile(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Distance along the route (metres, at each sample's middle) and the signal there (dBm)."""
        _, cells, lens = self._samples
        dist = np.cumsum(lens) - lens / 2
        rss = None if self.grid.rss_dbm is None else self.grid.rss_dbm[cells[:, 0], cells[:, 1]].astype(float)
        return dist, rss

    def edges_used(self) -> dict[int, float]:
        """Metres walked on each edge."""
        out: dict[int, float] = {}
        for e, a, b in self.parts:
            out[e] = out.get(e, 0.0) + abs(b - a) * float(self.network.length[e])
        return out

    def to_dict(self) -> dict:
        """``ctmap route --mode network --json``: the route JSON of grid mode plus ``mode`` and ``instructions``."""
        return {"objective": self.objective, "mode": self.mode, "path": np.asarray(self.path_m, float).tolist(),
                "cost": self.cost, "stats": dict(self.stats),
                "snap": {"start_m": float(self.snap["start_m"]), "end_m": float(self.snap["end_m"])},
                "twin_version": self.twin_version, "instructions": self.instructions}

    def step_lines(self) -> list[np.ndarray]:
        """One polyline (metres) per instruction step except ``arrive``."""
        groups, cur, label = [], [], None
        for e, a, b in self.parts:
            if a == b:
                continue
            lab = self.network.names[e] or self.network.kinds[e]
            if cur and lab != label:
                groups.append(cur)
                cur = []
            cur.append((e, a, b))
            label = lab
        if cur:
            groups.append(cur)
        return [self.network.parts_path(g) for g in groups]

    def to_geojson(self, twin=None) -> dict:
        """GeoJSON: one LineString feature per step in the local frame (``frame = "local"``, metres)
        and, when ``twin`` is georeferenced, the same steps in WGS84 (``frame = "wgs84"``)."""
        steps = [s for s in self.instructions if s["turn"] != "arrive"]
        lines = self.step_lines()
        base = {"objective": self.objective, "mode": self.mode, "cost": self.cost, "twin_version": self.twin_version}
        feats = [{"type": "Feature", "properties": {**base, **st, "step": i, "frame": "local", "units": "m"},
                  "geometry": {"type": "LineString", "coordinates": ln.tolist()}}
                 for i, (st, ln) in enumerate(zip(steps, lines))]
        crs = (getattr(twin, "manifest", None) or {}).get("crs") or {}
        if twin is not None and crs.get("epsg") and crs.get("origin_utm_m") is not None:
            feats += [{"type": "Feature", "properties": {**base, **st, "step": i, "frame": "wgs84", "crs": "EPSG:4326"},
                       "geometry": {"type": "LineString", "coordinates": twin.local_to_wgs84(ln).tolist()}}
                      for i, (st, ln) in enumerate(zip(steps, lines))]
        return {"type": "FeatureCollection", "properties": {"stats": dict(self.stats), "snap": dict(self.snap)},
                "features": feats}

    def __repr__(self) -> str:
        return f"NetworkRoute({self.objective!r}, {self.length_m:.0f} m, {len(self.parts)} parts, cost={self.cost:.6g})"


def _legs(network: Network, points, objective, opts, allowed, snap_radius, weights=None):
    """Search every leg between consecutive points; returns (parts, snaps, info)."""
    if objective in ADDITIVE:  # the compiled path; None where the general one must say what is wrong
        got = [network.leg_raw(a, b, objective, allowed=allowed, weights=weights, snap_radius=snap_radius, **opts)
               for (a, _), (b, _) in zip(points[:-1], points[1:])]
        if None not in got:
            snaps = [got[0][0]] + [g[1] for g in got]
            info = {"settled": int(sum(g[2]["settled"] for g in got))}
            if weights is None:  # the search's own sum: the route's cost (the same pieces, added in walking order)
                info["cost"] = float(sum(g[2]["cost"] for g in got))
            return (lambda: [p for g in got for p in network.leg_parts(g)]), snaps, info
    snaps = [network.snap(p, w, snap_radius, allowed) for p, w in points]
    parts, info = [], {"settled": 0}
    for a, b in zip(snaps[:-1], snaps[1:]):
        ps, inf = network.search(a, b, objective, allowed=allowed, weights=weights, **opts)
        parts += ps
        info["settled"] += inf.get("settled", inf.get("expanded", 0))
        if "bottleneck_dbm" in inf:
            info["bottleneck_dbm"] = min(info.get("bottleneck_dbm", np.inf), inf["bottleneck_dbm"])
    return parts, snaps, info


def _points(start, end, via):
    pts = [(start, "start")]
    pts += [(v, f"via point {i + 1}") for i, v in enumerate(via or ())]
    return pts + [(end, "end")]


def plan(network: Network, start, end, objective: str = "inverse-signal", *, snap_radius: float = 25.0,
         threshold_dbm: float = -100.0, lam: float = 1.0, via=(), avoid=None) -> NetworkRoute:
    """The optimal network route from ``start`` to ``end`` ((x, y) metres) through ``via`` points in
    order, never on an edge that meets an ``avoid`` polygon (shapely). NoSegment for a point beyond
    ``snap_radius`` of every street; NoRoute when the streets do not join the points (saying so when
    the avoid areas are what cut them)."""
    check_network_options(objective, threshold_dbm, lam, snap_radius)
    opts = {"threshold_dbm": threshold_dbm, "lam": lam}
    allowed = network.allowed_edges(avoid)
    points = _points(start, end, via)
    try:
        parts, snaps, info = _legs(network, points, objective, opts, allowed, snap_radius)
    except NoRoute:
        if avoid and allowed is not None and not allowed.all():
            try:
                _legs(network, points, objective, opts, None, snap_radius)
            except NoRoute:
                raise NoRoute("no route along the streets between these points") from None
            raise NoRoute(f"the avoid areas cut every street route between these points "
                          f"({int((~allowed).sum())} street segments avoided); give smaller avoid areas") from None
        raise
    return _finish(network, objective, parts, snaps, opts, info, snap_radius, allowed)


def _finish(network, objective, parts, snaps, opts, info, snap_radius, allowed) -> NetworkRoute:
    cost = info.pop("cost", None)
    if cost is None:
        parts = parts() if callable(parts) else parts
        cost = network.parts_value(parts, objective, **opts)
    route = NetworkRoute(network, objective, parts, cost, snap={"start_m": snaps[0].dist_m, "end_m": snaps[-1].dist_m},
                         options={**opts, "snap_radius": snap_radius}, info=info)

    def reference() -> NetworkRoute:  # the shortest route between the same snapped points (cum_power_ratio)
        ref = [] if objective != "shortest" else parts
        for a, b in zip(snaps[:-1], snaps[1:]) if objective != "shortest" else ():
            ref += network.search(a, b, "shortest", allowed=allowed)[0]
        return NetworkRoute(network, "shortest", ref, 0.0, snap={"start_m": 0.0, "end_m": 0.0})

    route.reference = reference
    return route


def alternatives(network: Network, start, end, k: int, objective: str = "inverse-signal", *,
                 snap_radius: float = 25.0, threshold_dbm: float = -100.0, lam: float = 1.0, via=(),
                 avoid=None) -> list[NetworkRoute]:
    """Up to ``k`` distinct routes by the module's penalty rule (the first is :func:`plan`'s)."""
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise InvalidQuery(f"alternatives must be a whole number >= 1, got {k!r}")
    if objective not in ADDITIVE:
        raise InvalidQuery(f"alternatives are computed for {', '.join(ADDITIVE)}; '{objective}' has one optimum "
                           "by a bottleneck, ask for it without --alternatives")
    best = plan(network, start, end, objective, snap_radius=snap_radius, threshold_dbm=threshold_dbm, lam=lam,
                via=via, avoid=avoid)
    kept = [best]
    opts = {"threshold_dbm": threshold_dbm, "lam": lam}
    allowed = network.allowed_edges(avoid)
    w = network.edge_values(objective, threshold_dbm, lam).copy()
    w = np.maximum(w, 1e-9 * network.length)  # an edge of zero cost (coverage) is still penalised
    last_used = best.edges_used()
    for _ in range(ALT_TRIES_PER_ROUTE * k):
        if len(kept) >= k:
            break
        for e in last_used:  # the last route found, kept or not, is made dearer
            w[e] *= 1.0 + ALT_PENALTY
        parts, snaps, info = _legs(network, _points(start, end, via), objective, opts, allowed, snap_radius, weights=w)
        cand = NetworkRoute(network, objective, parts, 0.0, snap={"start_m": 0.0, "end_m": 0.0})
        last_used = cand.edges_used()
        length = max(cand.length_m, 1e-9)
        if all(sum(m for e, m in last_used.items() if e in r.edges_used()) / length <= ALT_MAX_OVERLAP for r in kept):
            kept.append(_finish(network, objective, cand.parts, snaps, opts, info, snap_radius, allowed))
    for r in kept:
        r.info["alternatives_rule"] = {"penalty": ALT_PENALTY, "max_overlap": ALT_MAX_OVERLAP}
    return kept
