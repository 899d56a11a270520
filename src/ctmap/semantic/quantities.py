"""Passes 1 and 2 of the offline reader (:mod:`.parser`): points and numeric constraints.

:class:`QuantityPasses` is the part of the reader's state that turns numbers into meaning:
latitude/longitude and metre forms become point placeholders (``<p0>``), signal floors (dBm, or a
negative level next to a signal word with the unit left out) and
detour limits (percent, or a factor of the shortest route) are read and removed. Every number it
cannot read as one of these stays in the text, so the later passes refuse it by name. It relies on
the reader state's ``twin``, ``points``, ``threshold``, ``detour`` and ``fail``.
"""

from __future__ import annotations

import math
import re

from .phrases import NUM, NOT_A_PAIR, BARE_PAIR, DMS, DETOUR_LIMIT, DETOUR_PATTERNS, FRACTION, FRACTION_AFTER, FRACTION_PCT, EAST_NORTH, GEO_PATTERNS, METRE_PATTERNS, THRESHOLD_NO_UNIT, THRESHOLD_PATTERNS, THRESHOLD_WORD_NO_UNIT


class QuantityPasses:
    """Mixin of the reader state: pass 1 (points) and pass 2 (constraints)."""

    # ------------------------------------------------------------ pass 1
    def _add_point(self, x: float, y: float, label: str) -> str:
        if self.twin is not None:  # a point off the map is refused here, naming it, not read as an endpoint
            W, H = self.twin.nx * self.twin.cell_size, self.twin.ny * self.twin.cell_size
            if not (0.0 <= x <= W and 0.0 <= y <= H):
                self.fail(f"the point {label} is outside the map, which spans 0-{W:g} m east and 0-{H:g} m north; "
                          "give a point on the map")
        self.points.append((float(x), float(y), label))
        return f" <p{len(self.points) - 1}> "

    def extract_points(self, t: str) -> str:
        t = DMS.sub(lambda m: f"{float(m.group(1)) + float(m.group(2)) / 60 + float(m.group(3) or 0) / 3600:.7f}°{m.group(4)}", t)
        for pat, kind in GEO_PATTERNS:
            t = pat.sub(lambda m, kind=kind: self._geo(m, kind), t)
        for pat in METRE_PATTERNS:
            t = pat.sub(self._pair, t)
        odd = NOT_A_PAIR.search(t)  # "(100)", "(100, 100, 100)": brackets of numbers that are no point
        if odd:
            n = len(re.findall(NUM, odd.group(0)))
            self.fail(f"'{odd.group(0).strip()}' is not a point: give two numbers, x and y in metres (e.g. (40, 60)), not {n}")
        for pat, north_first in EAST_NORTH:  # "140 m east, 220 m north"
            t = pat.sub(lambda m, nf=north_first: self._add_point(
                float(m.group(2 if nf else 1)), float(m.group(1 if nf else 2)),
                f"({_fmt(m.group(2 if nf else 1))}, {_fmt(m.group(1 if nf else 2))})"), t)
        return re.sub(r"[\(\[]\s*(<p\d+>)\s*[\)\]]", r"\1", t)  # "(lon 24.94, lat 60.17)": the brackets are the point's

    def extract_points_bare(self, t: str) -> str:
        return BARE_PAIR.sub(self._pair, t)

    def _pair(self, m: re.Match) -> str:
        """A pair of numbers: metres, or a latitude/longitude when both carry 4+ decimals (60.168441, 24.939486)."""
        a, b = m.group(1), m.group(2)
        if all("." in v and len(v.split(".")[1]) >= 4 for v in (a, b)):
            crs = (self.twin.manifest.get("crs") or {}) if self.twin is not None else {}
            if not crs.get("epsg") or crs.get("origin_utm_m") is None:
                self.fail(f"'{m.group(0).strip()}' looks like a latitude/longitude but this twin is not georeferenced; "
                          "give the point in local metres, e.g. (40, 60)")
            for lat, lon in ((float(a), float(b)), (float(b), float(a))):
                if -90 <= lat <= 90 and -180 <= lon <= 180:
                    x, y = (float(v) for v in self.twin.wgs84_to_local([lon, lat]))
                    if 0 <= x <= self.twin.nx * self.twin.cell_size and 0 <= y <= self.twin.ny * self.twin.cell_size:
                        return self._add_point(x, y, f"lat {lat:g}, lon {lon:g} = ({x:.0f}, {y:.0f}) m")
            self.fail(f"'{m.group(0).strip()}' looks like a latitude/longitude but is not on this map; "
                      "say 'lat ..., lon ...' or give local metres")
        if all("." in v and len(v.split(".")[1]) >= 2 for v in (a, b)) and self._on_map_as_latlon(float(a), float(b)):
            # "60.169 24.944": metres with 3 decimals, or a latitude/longitude on this map? never guess
            self.fail(f"'{m.group(0).strip()}' could be metres or a latitude/longitude on this map; say "
                      f"'lat {a}, lon {b}' or give metres as whole numbers, e.g. ({float(a):.0f}, {float(b):.0f})")
        if all("." in v for v in (a, b)) and self._on_map_as_latlon(float(a), float(b), margin_m=300_000.0):
            self.latlon_like.append(m.group(0).strip())  # "61.0, 25.0": beside a latitude/longitude, one off the map
        return self._add_point(float(a), float(b), f"({_fmt(a)}, {_fmt(b)})")

    def _on_map_as_latlon(self, a: float, b: float, swap: bool = True, margin_m: float = 0.0) -> bool:
        crs = (self.twin.manifest.get("crs") or {}) if self.twin is not None else {}
        if not crs.get("epsg") or crs.get("origin_utm_m") is None:
            return False
        for lat, lon in ((a, b), (b, a)) if swap else ((a, b),):
            if -90 <= lat <= 90 and -180 <= lon <= 180:
                x, y = (float(v) for v in self.twin.wgs84_to_local([lon, lat]))
                w, h, d = self.twin.nx * self.twin.cell_size, self.twin.ny * self.twin.cell_size, margin_m
                if -d <= x <= w + d and -d <= y <= h + d:
                    return True
        return False

    def _geo(self, m: re.Match, kind: str) -> str:
        if kind == "latlon":
            lat, lon = float(m.group(1)), float(m.group(2))
        elif kind == "lonlat":
            lon, lat = float(m.group(1)), float(m.group(2))
        elif kind == "hemi_ne":
            lat = float(m.group(1)) * (-1 if m.group(2) == "s" else 1)
            lon = float(m.group(3)) * (-1 if m.group(4) == "w" else 1)
        elif kind in ("pre_ne", "pre_en"):  # "N60.17 E24.94"
            (h1, v1), (h2, v2) = (m.group(1), m.group(2)), (m.group(3), m.group(4))
            sgn = {"n": 1, "e": 1, "s": -1, "w": -1}
            lat, lon = (float(v1) * sgn[h1], float(v2) * sgn[h2]) if kind == "pre_ne" else (float(v2) * sgn[h2], float(v1) * sgn[h1])
        elif kind == "hemi_en":
            lon = float(m.group(1)) * (-1 if m.group(2) == "w" else 1)
            lat = float(m.group(3)) * (-1 if m.group(4) == "s" else 1)
        else:  # "degrees": latitude first, unless only the other order lies on this map
            lat, lon = float(m.group(1)), float(m.group(2))
            if not self._on_map_as_latlon(lat, lon, swap=False) and self._on_map_as_latlon(lon, lat, swap=False):
                lat, lon = lon, lat
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self.fail(f"'{m.group(0).strip()}' is not a valid latitude/longitude")
        crs = (self.twin.manifest.get("crs") or {}) if self.twin is not None else {}
        if not crs.get("epsg") or crs.get("origin_utm_m") is None:
            self.fail(f"'{m.group(0).strip()}' is a latitude/longitude but this twin is not georeferenced; "
                      "give the point in local metres, e.g. (40, 60)")
        x, y = (float(v) for v in self.twin.wgs84_to_local([lon, lat]))
        W, H = self.twin.nx * self.twin.cell_size, self.twin.ny * self.twin.cell_size
        off = math.hypot(max(0.0, -x, x - W), max(0.0, -y, y - H))
        if off > 0:
            self.fail(f"'{m.group(0).strip()}' (lat {lat:g}, lon {lon:g}) lies {_distance(off)} outside this map "
                      f"({W:.0f} x {H:.0f} m); give a point on the map")
        return self._add_point(x, y, f"lat {lat:g}, lon {lon:g} = ({x:.0f}, {y:.0f}) m")

    # ------------------------------------------------------------ pass 2
    def extract_constraints(self, t: str) -> str:
        for pat in THRESHOLD_PATTERNS:
            t = pat.sub(self._threshold, t)
        t = THRESHOLD_NO_UNIT.sub(self._threshold_no_unit, t)
        t = THRESHOLD_WORD_NO_UNIT.sub(self._threshold_no_unit, t)
        t = DETOUR_LIMIT.sub(r"\1", t)  # "detour limit 1.5x": a detour of 1.5x
        t = FRACTION.sub(lambda m: FRACTION_PCT[m.group(1)], t)  # "a quarter longer": 25% longer
        t = FRACTION_AFTER.sub(lambda m: m.group(1) + FRACTION_PCT[m.group(2)], t)  # "detour at most a fifth": 20%
        for pat, kind in DETOUR_PATTERNS:
            t = pat.sub(lambda m, kind=kind: self._detour(m, kind), t)
        return t

    def _threshold(self, m: re.Match) -> str:
        v = float(m.group(1))
        if v > 0:
            self.fail(f"'{m.group(0).strip()}': a received power of +{v:g} dBm is not plausible here; "
                      f"did you mean -{v:g} dBm?")
        if v < -150:  # below any receiver's sensitivity: a slip (-20.0 for -200?), never guessed
            self.fail(f"'{m.group(0).strip()}': a signal floor of {v:g} dBm is below any receiver's sensitivity; "
                      "give a floor between -150 and -30 dBm (e.g. -90 dBm)")
        if self.threshold is not None and self.threshold != v:
            self.fail(f"two different signal floors ({self.threshold:g} and {v:g} dBm)")
        self.threshold = v
        return " | "

    def _threshold_no_unit(self, m: re.Match) -> str:
        """"signal above -85": dBm is the only unit a negative signal level of -30 .. -150 can carry."""
        v = float(m.group(1))
        if not -150.0 <= v <= -30.0 or _unit_follows(m.string[m.end():]):
            return m.group(0)  # left in the text: refused by name ("above -90 kg" names no floor)
        self.notes.append(f"'{m.group(0).strip()}': read as {v:g} dBm")
        return self._threshold(m)

    def _detour(self, m: re.Match, kind: str) -> str:
        v = 2.0 if kind == "twice" else float(m.group(1))
        if kind == "within" and v >= 100:  # "within 120% of the shortest": 20 % longer, or 120 % longer? never guess
            self.fail(f"'{m.group(0).strip()}': say how much longer, e.g. 'at most {v - 100:g}% longer' or "
                      f"'at most {v / 100:g} times the shortest'")
        d = v / 100.0 if kind in ("pct", "within") else v - 1.0
        if d < 0:
            self.fail(f"'{m.group(0).strip()}': a route cannot be shorter than the shortest route")
        if self.detour is not None and abs(self.detour - d) > 1e-12:
            self.fail("two different detour limits")
        self.detour = d
        return " | "


#: words after a number that make it something other than a signal level (the reader refuses them by name)
UNIT_WORDS = frozenset("kg g gr gram grams kilo kilos kilogram kilograms lb lbs pound pounds oz ton tons tonnes "
                       "w watt watts kw mw mwatt dbw db dbi dbd v volt volts a amp amps hz khz mhz ghz "
                       "m meter meters metre metres km kms mi mile miles ft feet foot yd yards in inch inches "
                       "s sec secs second seconds min mins minute minutes h hr hrs hour hours kmh kph mph "
                       "percent pct c f k degree degrees deg bar bars".split())
#: short words that may follow a unitless floor ("above -90 the whole way", "above -90 or so")
_SHORT_OK = frozenset("and or the on all for to at in if so as by is be it i my me we way pls plz ok "
                      "but then too now".split())


def _unit_follows(rest: str) -> bool:
    """Whether the text right after a unitless number starts with a unit, or with a short word that
    may be one (so the number is not read as dBm)."""
    m = re.match(r"\s*([^\W\d_]+)", rest)
    if not m:
        return False
    w = m.group(1).lower()
    return w in UNIT_WORDS or (len(w) <= 3 and w not in _SHORT_OK)


def _fmt(s: str) -> str:
    v = float(s)
    return f"{v:g}"


def _distance(m: float) -> str:
    return f"{m / 1000:.1f} km" if m >= 1000 else f"{m:.0f} m"
