"""Offline reader of route queries: words in, :class:`RouteRequest` out, or NotUnderstood.

The reader works in four passes over a normalised copy of the text (lower case, accents removed,
unicode dashes unified):

1. **Points**: latitude/longitude forms (``lat 60.17 lon 24.94``, ``60.17°N 24.94°E``,
   ``gps (60.17, 24.94)``; only on a georeferenced twin) and metre forms (``(40, 60)``, ``[40 60]``,
   ``x=40 y=60``, ``x: 40, y: 60``, and bare ``40 60`` pairs) become placeholders.
2. **Constraints**: signal floors (``stay above -90 dBm``, ``never below -95 dBm``, ``-90 dBm or
   better``) and detour limits (``no more than 20% longer``, ``within 20% of the shortest route``,
   ``at most 1.2 times the shortest``) are read and removed.
3. **Objectives**: phrases for the strongest signal, the bottleneck (``maximise the weakest
   signal``), the shortest route, avoiding dead zones, a balance, or the paper's Algorithm 1.
4. **Endpoints**: role words (``from``, ``starting at``, ``to``, ``towards``, ``between .. and ..``)
   assign each point or landmark name to the start or the end. Names match the twin's landmarks
   and aliases tolerantly (case, accents, small typos, a unique word such as "the station").

Whatever is left must be filler ("please find me the way"); any other word, number or unit means
the query says something the reader does not understand, and the answer is :class:`NotUnderstood`
naming what was understood and what is missing or unclear. The reader never guesses.
"""

from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass

from rapidfuzz import fuzz

from ..errors import NotUnderstood
from .request import DEFAULT_OBJECTIVE, DEFAULT_THRESHOLD_DBM, RouteRequest

NUM = r"[-+]?\d+(?:\.\d+)?"
_UNIT_M = r"(?:\s*(?:m|meters?|metres?)\b)?"
_DBM = r"\s*(?:dbm|db)\b"
_PCT = rf"({NUM})\s*(?:%|percent\b|per cent\b|pct\b)"
_SHORTEST_REF = r"(?:\s*(?:than|of)\s*(?:the\s*)?(?:shortest|direct|most direct|straight)(?:\s*(?:route|path|one|way|distance|length|option))?)"
_LONGER = rf"(?:\s*(?:longer|more distance|more walking|extra(?:\s*(?:distance|length|walking))?|detour|additional distance){_SHORTEST_REF}?)"
_QUANT = r"(?:no more than|not more than|at most|up to|max(?:imum)?|less than|under|no longer than|not longer than|only)"

# ---------------------------------------------------------------- pass 1: points
_GEO_PATTERNS = [
    # lat 60.17, lon 24.94   /  latitude 60.17 longitude 24.94  /  lat=60.17 lng=24.94
    (re.compile(rf"\blat(?:itude)?\s*[=:]?\s*({NUM})\s*°?\s*[,;]?\s*(?:and\s+)?(?:lon(?:gitude)?|lng|long)\s*[=:]?\s*({NUM})\s*°?"), "latlon"),
    (re.compile(rf"\b(?:lon(?:gitude)?|lng|long)\s*[=:]?\s*({NUM})\s*°?\s*[,;]?\s*(?:and\s+)?lat(?:itude)?\s*[=:]?\s*({NUM})\s*°?"), "lonlat"),
    # 60.17°N 24.94°E (hemisphere letters), optionally in parentheses
    (re.compile(rf"\(?\s*({NUM})\s*°?\s*([ns])\b\s*[,;]?\s*({NUM})\s*°?\s*([ew])\b\s*\)?"), "hemi_ne"),
    (re.compile(rf"\(?\s*({NUM})\s*°?\s*([ew])\b\s*[,;]?\s*({NUM})\s*°?\s*([ns])\b\s*\)?"), "hemi_en"),
    # gps / lat,lon / lat/lon (60.17, 24.94)
    (re.compile(rf"\b(?:gps|wgs ?84|lat\s*[/,]\s*lon(?:g)?|latlon|lat-lon)\s*(?:coordinates?)?\s*[=:]?\s*[\(\[]?\s*({NUM})\s*°?\s*[,;\s]\s*({NUM})\s*°?\s*[\)\]]?"), "latlon"),
    (re.compile(rf"\b(?:lon(?:g)?\s*[/,]\s*lat|lonlat|lon-lat)\s*(?:coordinates?)?\s*[=:]?\s*[\(\[]?\s*({NUM})\s*°?\s*[,;\s]\s*({NUM})\s*°?\s*[\)\]]?"), "lonlat"),
]
_METRE_PATTERNS = [
    re.compile(rf"[\(\[]\s*(?:x\s*[=:]\s*)?({NUM}){_UNIT_M}\s*[,;]?\s*(?:y\s*[=:]\s*)?({NUM}){_UNIT_M}\s*[\)\]]"),
    re.compile(rf"\bx\s*[=:]?\s*({NUM}){_UNIT_M}\s*[,;]?\s*(?:and\s+)?y\s*[=:]?\s*({NUM}){_UNIT_M}"),
]
_BARE_PAIR = re.compile(rf"(?<![\w.\-+<])({NUM}){_UNIT_M}\s*(?:,\s*|\s+)({NUM}){_UNIT_M}(?![\w.%>])(?!\s*(?:%|percent|dbm|db\b))")

# ---------------------------------------------------------------- pass 2: constraints
_THRESHOLD_PATTERNS = [
    re.compile(rf"(?:(?:stay|staying|stays|keep|keeping|remain|remaining|be|is|being|with)\s+(?:the\s+)?(?:signal\s+|rss\s+|coverage\s+|reception\s+)?)?"
               rf"(?:above|over|at least|no less than|not less than|not below|never below|never under|not under|"
               rf"no weaker than|not weaker than|better than|stronger than|higher than|greater than|>=?)\s*({NUM}){_DBM}"),
    re.compile(rf"(?:never|not|doesn'?t|does not|don'?t|do not|without|no)\s+(?:ever\s+)?(?:let\s+(?:the\s+)?signal\s+)?(?:the\s+signal\s+)?"
               rf"(?:drop|drops|dropping|fall|falls|falling|go|goes|going|get|gets|dip|dips|dipping)\s+(?:below|under|beneath)\s*({NUM}){_DBM}"),
    re.compile(rf"(?:signal|rss|reception|coverage)?\s*(?:of\s+)?({NUM}){_DBM}\s*(?:or (?:better|more|above|stronger|higher)|minimum|min\b|at (?:least|minimum)|floor)"),
    re.compile(rf"(?:minimum|min|threshold|floor)\s*(?:signal|rss|power|level)?\s*(?:of|at|=|:)?\s*({NUM}){_DBM}"),
]
_DETOUR_PATTERNS = [
    (re.compile(rf"(?:(?:a|with)\s+)?(?:detour|extra (?:distance|length)|overhead)\s*(?:of\s*)?{_QUANT}?\s*{_PCT}"), "pct"),
    (re.compile(rf"within\s*{_PCT}{_SHORTEST_REF}"), "pct"),
    (re.compile(rf"{_QUANT}\s*{_PCT}{_LONGER}"), "pct"),
    (re.compile(rf"{_PCT}{_LONGER}\s*(?:at most|max(?:imum)?|tops)"), "pct"),
    (re.compile(rf"(?:{_QUANT}|within)\s*({NUM})\s*(?:x|times)\s*(?:the\s*)?(?:length\s*of\s*(?:the\s*)?)?"
                rf"(?:shortest|direct)(?:\s*(?:route|path|one|way|distance|length))?"), "factor"),
]

# ---------------------------------------------------------------- pass 3: objectives
_NEG = r"(?:not|no|never|avoid|avoiding|without|instead of|rather than|other than|except|don't|dont|isn't|doesn't)\s+(?:[\w']+\s+){0,2}"
_OBJECTIVE_PATTERNS = [
    ("paper", r"algorithm\s*1|(?:the\s+)?paper'?s?\s+(?:algorithm|method|objective|route)|modified dijkstra"),
    ("widest", r"(?:maximi[sz]e|maximi[sz]ing|best|highest|strongest|largest|max(?:imum)?)\s+(?:the\s+)?(?:weakest|minimum|min|worst[- ]case|lowest|bottleneck)(?:\s+(?:signal|rss|point|link|reception))?"
               r"|bottleneck|widest"),
    ("coverage", r"(?:avoid(?:ing|s)?|minimi[sz]e|minimi[sz]ing|fewest|least|no|without)\s+(?:the\s+)?(?:any\s+)?(?:dead[- ]?zones?|outages?|coverage (?:holes?|gaps?)|signal (?:holes?|gaps?|loss)|no[- ]signal (?:areas?|zones?|spots?)|"
                 r"(?:weak|poor|bad|low)[- ](?:signal|coverage|reception)(?: (?:areas?|zones?|spots?|patches))?|weak spots?|"
                 r"(?:signal |radio )?shadows?|shadowed areas?|blockages?|drop[- ]?outs?|disconnections?|(?:metres|meters|time|distance) (?:without|below|out of) (?:signal|coverage))"
                 r"|(?:fewest|least|minimum)\s+(?:metres|meters|distance)\s+(?:below|under)\s+(?:the\s+)?threshold|outage[- ]aware|coverage[- ]aware"),
    ("inverse-signal", r"(?:strongest|best|highest|maximum|max|strong|good|great|excellent|most|maximi[sz](?:e|ed|ing)(?:\s+the)?)\s*[- ]?(?:possible\s+)?(?:signal|reception|coverage|connectivity|connection|rss|network|5g|mmwave|bars)(?:\s+strength|\s+quality)?"
                       r"|best[- ]connected|most (?:reliable|stable|robust|connected)|well[- ]connected|strongest|signal[- ]aware|connectivity[- ]aware|signal[- ]optimi[sz]ed"),
    ("shortest", r"shortest|quickest|fastest|(?:as\s+)?quickly(?:\s+as\s+possible)?|as fast as possible|most direct|(?:direct|short)\s+(?:route|path|way)|minimum distance|least distance|as short as possible|fewest (?:metres|meters|steps)|least walking"),
    ("balanced", r"(?:balanced|balance|trade[- ]?off|compromise|good mix|middle ground)(?:\s+(?:between|of)\s+(?:the\s+)?(?:distance|length)\s+and\s+(?:the\s+)?(?:signal|coverage|connectivity|reception))?"
                 r"|best of both"),
]
_OBJECTIVE_RES = [(name, re.compile(rf"\b(?:{pat})\b")) for name, pat in _OBJECTIVE_PATTERNS]
_UNSUPPORTED = re.compile(r"\b(?:weakest|worst|poorest|lowest|longest|slowest)\b(?:\s+(?:signal|route|path|coverage|reception))?")
_OBJECTIVE_WORDS = {
    "inverse-signal": "the strongest signal", "widest": "the best weakest-point signal", "shortest": "the shortest route",
    "coverage": "the fewest metres below the signal threshold", "balanced": "a balance of length and signal",
    "paper": "the paper's Algorithm 1",
}

# ---------------------------------------------------------------- pass 4: endpoints
_START_KW = ["starting from", "starting at", "start from", "start at", "start in", "starting point", "beginning at",
             "begin at", "leaving from", "leave from", "departing from", "depart from", "i'm at", "i am at", "we're at",
             "we are at", "currently at", "origin", "from", "leaving", "departing", "start"]
_END_KW = ["ending at", "end at", "end up at", "arriving at", "arrive at", "heading to", "headed to", "heading for",
           "destination", "towards", "toward", "into", "until", "till", "reaching", "reach", "to", "end"]
_SUPPORTED_NOT = ["via", "through", "past", "avoid", "avoiding", "passing", "stopping", "stop at", "and back",
                  "round trip", "return trip", "and return"]
_HARD_STOP = {",", ".", ";", "!", "?", ":", "|", "(", ")"}
_ARTICLES = {"the", "a", "an", "my", "our"}
_PLACE_FILLER = {"point", "location", "position", "coordinates", "coordinate", "cell", "spot", "place", "the", "a",
                 "an", "at", "my", "our", "metres", "meters", "m", "local"}
FILLER = set("""
find show give get me us a an the my our path paths route routes way walk walking go going navigate navigation
directions direction please pls can could would will you i we want wants need needs like what whats is are be s
how do does should take bring lead guide plan compute calculate suggest recommend tell which there here one option
trip journey with while using use along all whole entire time times throughout at of for on by in that has have
having and also keeping keep staying stay signal coverage mmwave data connection connectivity reception network 5g
wireless radio rss level strength point location position coordinates coordinate cell place spot metres meters m
now today hey hi ok okay thanks thank pedestrian possible as it this best good nice optimal optimised optimized ideal
preferred quality so just what's where's but run keeps gives has offers let lets let's am i'd id i'm im some
any kindly pick choose footpath sidewalk foot
""".split())


@dataclass
class _Place:
    role: str | None  # "start", "end" or None (not yet assigned)
    point: tuple[float, float]
    label: str  # how it reads in messages
    landmark: str | None = None


def normalize(text: str) -> str:
    """Lower case, accents removed, dashes and quotes unified, spaces collapsed."""
    t = unicodedata.normalize("NFKD", str(text))
    t = "".join(c for c in t if not unicodedata.combining(c))
    t = t.replace("\u2212", "-").replace("\u2013", "-").replace("\u2014", " - ").replace("\u2019", "'")
    t = t.replace("\u2018", "'").replace("\u201c", '"').replace("\u201d", '"').replace("<", " ").replace(">", " ")
    t = t.lower().replace('"', " ")
    return re.sub(r"\s+", " ", t).strip()


def parse_query(text: str, twin) -> RouteRequest:
    """Read a route query against ``twin`` (its landmarks, its georeference).

    Returns a :class:`RouteRequest` in metres (local frame). Landmark endpoints are the centres of
    the landmarks' nearest walkable cells (``Landmark.cell_m``). Raises :class:`NotUnderstood` when
    any part of the query is not understood, saying what was understood and what is missing.
    """
    if not isinstance(text, str) or not text.strip():
        raise NotUnderstood("the query is empty; ask for example 'strongest-signal path from (40, 60) to (620, 410)'")
    if len(text) > 2000:
        raise NotUnderstood("the query is longer than 2000 characters; ask for one route in a sentence or two")
    state = _State(twin)
    t = normalize(text)
    t = state.extract_points(t)
    t = state.extract_constraints(t)
    t = state.extract_points_bare(t)
    t = state.extract_objectives(t)
    state.assign_endpoints(t)
    return state.request()


class _State:
    """Everything understood so far about one query (so errors can say what was understood)."""

    def __init__(self, twin):
        self.twin = twin
        self.points: list[tuple[float, float, str]] = []  # (x, y, label) by placeholder index
        self.threshold: float | None = None
        self.detour: float | None = None
        self.objectives: list[str] = []
        self.places: list[_Place] = []

    # ------------------------------------------------------------ messages
    def understood(self) -> str:
        parts = []
        for p in self.places:
            parts.append(f"{p.role or 'a place'} {p.label}")
        if self.objectives:
            parts.append("objective " + " and ".join(_OBJECTIVE_WORDS[o] for o in self.objectives))
        if self.threshold is not None:
            parts.append(f"signal floor {self.threshold:g} dBm")
        if self.detour is not None:
            parts.append(f"at most {self.detour * 100:g}% longer than the shortest route")
        return "; ".join(parts) if parts else "nothing yet"

    def fail(self, problem: str):
        raise NotUnderstood(f"{problem} (understood so far: {self.understood()})", understood=self.understood())

    # ------------------------------------------------------------ pass 1
    def _add_point(self, x: float, y: float, label: str) -> str:
        self.points.append((float(x), float(y), label))
        return f" <p{len(self.points) - 1}> "

    def extract_points(self, t: str) -> str:
        for pat, kind in _GEO_PATTERNS:
            t = pat.sub(lambda m, kind=kind: self._geo(m, kind), t)
        for pat in _METRE_PATTERNS:
            t = pat.sub(lambda m: self._add_point(float(m.group(1)), float(m.group(2)),
                                                  f"({_fmt(m.group(1))}, {_fmt(m.group(2))})"), t)
        return t

    def extract_points_bare(self, t: str) -> str:
        return _BARE_PAIR.sub(lambda m: self._add_point(float(m.group(1)), float(m.group(2)),
                                                         f"({_fmt(m.group(1))}, {_fmt(m.group(2))})"), t)

    def _geo(self, m: re.Match, kind: str) -> str:
        if kind == "latlon":
            lat, lon = float(m.group(1)), float(m.group(2))
        elif kind == "lonlat":
            lon, lat = float(m.group(1)), float(m.group(2))
        elif kind == "hemi_ne":
            lat = float(m.group(1)) * (-1 if m.group(2) == "s" else 1)
            lon = float(m.group(3)) * (-1 if m.group(4) == "w" else 1)
        else:  # hemi_en
            lon = float(m.group(1)) * (-1 if m.group(2) == "w" else 1)
            lat = float(m.group(3)) * (-1 if m.group(4) == "s" else 1)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self.fail(f"'{m.group(0).strip()}' is not a valid latitude/longitude")
        crs = (self.twin.manifest.get("crs") or {}) if self.twin is not None else {}
        if not crs.get("epsg") or crs.get("origin_utm_m") is None:
            self.fail(f"'{m.group(0).strip()}' is a latitude/longitude but this twin is not georeferenced; "
                      "give the point in local metres, e.g. (40, 60)")
        x, y = (float(v) for v in self.twin.wgs84_to_local([lon, lat]))
        return self._add_point(x, y, f"lat {lat:g}, lon {lon:g} = ({x:.0f}, {y:.0f}) m")

    # ------------------------------------------------------------ pass 2
    def extract_constraints(self, t: str) -> str:
        for pat in _THRESHOLD_PATTERNS:
            t = pat.sub(self._threshold, t)
        for pat, kind in _DETOUR_PATTERNS:
            t = pat.sub(lambda m, kind=kind: self._detour(m, kind), t)
        return t

    def _threshold(self, m: re.Match) -> str:
        v = float(m.group(1))
        if v > 0:
            self.fail(f"'{m.group(0).strip()}': a received power of +{v:g} dBm is not plausible here; "
                      f"did you mean -{v:g} dBm?")
        if self.threshold is not None and self.threshold != v:
            self.fail(f"two different signal floors ({self.threshold:g} and {v:g} dBm)")
        self.threshold = v
        return " | "

    def _detour(self, m: re.Match, kind: str) -> str:
        v = float(m.group(1))
        d = v / 100.0 if kind == "pct" else v - 1.0
        if d < 0:
            self.fail(f"'{m.group(0).strip()}': a route cannot be shorter than the shortest route")
        if self.detour is not None and abs(self.detour - d) > 1e-12:
            self.fail("two different detour limits")
        self.detour = d
        return " | "

    # ------------------------------------------------------------ pass 3
    def extract_objectives(self, t: str) -> str:
        for name, pat in _OBJECTIVE_RES:
            for m in list(pat.finditer(t)):
                before = t[max(0, m.start() - 30):m.start()]
                if re.search(rf"\b{_NEG}$", before):
                    self.fail(f"'{before.split()[-1]} ... {m.group(0)}': negated objectives are not understood; "
                              "say what the route should optimise")
                if name not in self.objectives:
                    self.objectives.append(name)
            t = pat.sub(" | ", t)
        bad = _UNSUPPORTED.search(t)
        if bad:
            self.fail(f"'{bad.group(0)}' is not something CTMap plans for; ask for the strongest signal, the "
                      "shortest route, a signal floor (e.g. 'stay above -90 dBm') or a balance")
        return t

    # ------------------------------------------------------------ pass 4
    def assign_endpoints(self, t: str) -> None:
        t = re.sub(r"\b(want|wants|need|needs|like|have|has|how|trying|try|able|wish|plan|planning)\s+to\b", r"\1", t)
        for w in _SUPPORTED_NOT:
            if re.search(rf"\b{re.escape(w)}\b", t):
                self.fail(f"'{w}' (intermediate stops, areas to avoid, round trips) is not supported; "
                          "ask for one route from a start to a destination")
        tokens = re.findall(r"<p\d+>|[-+]?\d+(?:\.\d+)?(?![a-z0-9])|[a-z0-9][a-z0-9'\-]*|[,.;!?:|()%]", t)
        segments = _segments(tokens)
        leftovers: list[str] = []
        for k, (role, words) in enumerate(segments):
            if role == "between":
                self._between(words)
            elif role is None:
                # a place right before "to" ("the station to the library") is the start
                next_role = segments[k + 1][0] if k + 1 < len(segments) else None
                self._unroled(words, leftovers, "start" if next_role == "end" else None)
            else:
                self._roled(role, words)
        if leftovers:
            self.fail(f"did not understand '{self._show(leftovers)}'")
        unassigned = [p for p in self.places if p.role is None]
        if unassigned:
            self.fail(f"{', '.join(p.label for p in unassigned)}: not clear whether start or destination; "
                      "say 'from ... to ...'")
        for role in ("start", "end"):
            n = sum(p.role == role for p in self.places)
            if n > 1:
                self.fail(f"more than one {role} given ({', '.join(p.label for p in self.places if p.role == role)})")

    def _show(self, words: list[str]) -> str:
        """Words as the user wrote them (placeholders shown as their points)."""
        return " ".join(self.points[int(w[2:-1])][2] if re.fullmatch(r"<p\d+>", w) else w for w in words)

    def _roled(self, role: str, words: list[str]) -> None:
        place, rest = self._resolve_prefix(words)
        what = "start" if role == "start" else "destination"
        if place is None:
            if not words or all(w in FILLER for w in words):
                self.fail(f"the {what} is missing or not a known place or point")
            self.fail(f"the {what} '{self._show(words)}' is not a point or a known place "
                      f"({self._landmark_hint()})")
        place.role = role
        self.places.append(place)
        junk = [w for w in rest if w not in FILLER]
        if junk:
            self.fail(f"did not understand '{self._show(junk)}' after the {what} {place.label}")

    def _unroled(self, words: list[str], leftovers: list[str], role: str | None) -> None:
        # the longest suffix that is a place; the words before it must be filler
        for i in range(len(words)):
            suffix = words[i:]
            if all(w in FILLER for w in suffix):
                break
            place = self._resolve(suffix)
            if place is not None:
                place.role = role
                self.places.append(place)
                leftovers.extend(w for w in words[:i] if w not in FILLER)
                return
        leftovers.extend(w for w in words if w not in FILLER)

    def _between(self, words: list[str]) -> None:
        for i, w in enumerate(words):
            if w == "and":
                a, ra = self._resolve_prefix(words[:i])
                b, rb = self._resolve_prefix(words[i + 1:])
                if a is not None and b is not None and not [x for x in ra + rb if x not in FILLER]:
                    a.role, b.role = "start", "end"
                    self.places += [a, b]
                    return
        self.fail(f"'between {self._show(words)}': expected 'between <place> and <place>'")

    def _resolve_prefix(self, words: list[str]):
        """The longest prefix of ``words`` that is a place, and the remaining words."""
        for n in range(len(words), 0, -1):
            place = self._resolve(words[:n])
            if place is not None:
                return place, words[n:]
        return None, words

    def _resolve(self, words: list[str]) -> _Place | None:
        """A point placeholder (with place filler around it) or a landmark name, else None."""
        core = [w for w in words if w not in _PLACE_FILLER]
        if len(core) == 1 and re.fullmatch(r"<p\d+>", core[0]):
            x, y, label = self.points[int(core[0][2:-1])]
            return _Place(None, (x, y), label)
        if any(re.fullmatch(r"<p\d+>", w) for w in words):
            return None
        while words and words[0] in _ARTICLES:
            words = words[1:]
        if not words:
            return None
        lm = match_landmark(" ".join(words), self.twin.landmarks if self.twin is not None else [],
                            on_ambiguous=self.fail)
        if lm is None:
            return None
        return _Place(None, (float(lm.cell_m[0]), float(lm.cell_m[1])), f"'{lm.name}'", landmark=lm.name)

    def _landmark_hint(self) -> str:
        lms = self.twin.landmarks if self.twin is not None else []
        if not lms:
            return "this twin has no named places; give coordinates in metres, e.g. (40, 60)"
        names = ", ".join(lm.name for lm in lms[:8])
        more = f" and {len(lms) - 8} more" if len(lms) > 8 else ""
        return f"known places include {names}{more}"

    # ------------------------------------------------------------ result
    def request(self) -> RouteRequest:
        start = [p for p in self.places if p.role == "start"]
        end = [p for p in self.places if p.role == "end"]
        missing = [w for w, lst in (("the start (say 'from ...')", start), ("the destination (say 'to ...')", end)) if not lst]
        if missing:
            self.fail("missing " + " and ".join(missing))
        s, e = start[0], end[0]
        if abs(s.point[0] - e.point[0]) < 1e-9 and abs(s.point[1] - e.point[1]) < 1e-9:
            self.fail("the start and the destination are the same place")
        objective, assumed = self._objective()
        landmarks = {p.role: p.landmark for p in (s, e) if p.landmark}
        return RouteRequest(start=s.point, end=e.point, objective=objective, threshold_dbm=self.threshold,
                            max_detour=self.detour, landmarks=landmarks, assumed=assumed)

    def _objective(self) -> tuple[str, list[str]]:
        objs = set(self.objectives)
        assumed: list[str] = []
        if self.threshold is not None:
            if objs - {"coverage", "inverse-signal", "shortest"}:
                self.fail("a signal floor together with " + " and ".join(_OBJECTIVE_WORDS[o] for o in self.objectives)
                          + " is contradictory; ask for one")
            if self.detour is not None and "shortest" in objs:
                self.fail("'shortest' and a detour limit together are contradictory")
            return "coverage", assumed
        if len(objs) > 1:
            if objs == {"coverage", "inverse-signal"}:
                return "coverage", [f"'avoid dead zones' uses the default signal floor {DEFAULT_THRESHOLD_DBM:g} dBm"]
            self.fail("asked for " + " and ".join(_OBJECTIVE_WORDS[o] for o in self.objectives) + " at once; say "
                      "'balanced', or the strongest signal with a detour limit such as 'no more than 20% longer'")
        obj = next(iter(objs), None)
        if self.detour is not None and obj == "shortest":
            self.fail("a detour limit together with the shortest route is contradictory")
        if obj is None:
            assumed.append(f"no objective named; used the default ({DEFAULT_OBJECTIVE}: strongest signal)")
            return DEFAULT_OBJECTIVE, assumed
        if obj == "coverage":
            assumed.append(f"used the default signal floor {DEFAULT_THRESHOLD_DBM:g} dBm")
        return obj, assumed


def _segments(tokens: list[str]) -> list[tuple[str | None, list[str]]]:
    """Split tokens into (role, words) segments at role keywords and hard stops."""
    kws = sorted([(k.split(), "start") for k in _START_KW] + [(k.split(), "end") for k in _END_KW]
                 + [(["between"], "between")], key=lambda kv: -len(kv[0]))
    segs: list[list] = [[None, []]]
    i = 0
    while i < len(tokens):
        tok = tokens[i]
        if tok in _HARD_STOP:
            if tok == ":" and segs[-1][0] is not None and not segs[-1][1]:  # "start: (1, 2)"
                i += 1
                continue
            segs.append([None, []])
            i += 1
            continue
        for kw, role in kws:
            if tokens[i:i + len(kw)] == kw and not (role == "end" and kw == ["to"] and segs[-1][0] == "between"):
                segs.append([role, []])
                i += len(kw)
                break
        else:
            segs[-1][1].append(tok)
            i += 1
    out = [(r, w) for r, w in segs if w or r is not None]
    return out


def _fmt(s: str) -> str:
    v = float(s)
    return f"{v:g}"


# ---------------------------------------------------------------- landmark matching
def _tokens(s: str) -> list[str]:
    return re.findall(r"[a-z0-9][a-z0-9'\-]*", normalize(s).replace("_", " "))


def _token_score(cand: list[str], name: list[str]) -> float:
    """Mean best fuzzy ratio of each query word against the name's words; 0 unless every word matches.

    Short words (<= 3 characters) and numbers must match exactly, so "Building A" never matches
    "Building B"; longer words may carry a small typo (ratio >= 80).
    """
    if not cand or not name:
        return 0.0
    total = 0.0
    for w in cand:
        if len(w) <= 3 or w.isdigit():
            best = 100.0 if w in name else 0.0
        else:
            best = max(fuzz.ratio(w, n) for n in name)
        if best < 80:
            return 0.0
        total += best
    return total / len(cand)


def landmark_score(query: str, lm) -> float:
    """How well ``query`` names landmark ``lm`` (0..100): its name, aliases, or its kind."""
    q = _tokens(query)
    while q and q[0] in _ARTICLES:
        q = q[1:]
    if not q:
        return 0.0
    best = 0.0
    for name in [lm.name, *lm.aliases]:
        n = _tokens(name)
        while n and n[0] in _ARTICLES:
            n = n[1:]
        if q == n:
            return 100.0
        whole = fuzz.ratio(" ".join(q), " ".join(n)) if len(" ".join(q)) >= 5 else 0.0
        if whole >= 92:  # a typo across the whole name ("centralstation"); "building a/b" stay apart (90)
            best = max(best, whole * 0.99)
        best = max(best, _token_score(q, n) * 0.95)  # words of the name ("the station")
    kind = _tokens(lm.kind or "")
    if kind and _token_score(q, kind) > 0:
        best = max(best, _token_score(q, kind) * 0.9)
    return best


def match_landmark(query: str, landmarks, *, threshold: float = 75.0, on_ambiguous=None):
    """The landmark that ``query`` names, or None.

    Scores every landmark with :func:`landmark_score`; returns the best when it reaches
    ``threshold`` and no other landmark scores within 3 points of it. When several do, calls
    ``on_ambiguous(message)`` (which should raise) or returns None.
    """
    scored = sorted(((landmark_score(query, lm), i) for i, lm in enumerate(landmarks)), reverse=True)
    if not scored or scored[0][0] < threshold:
        return None
    top, i0 = scored[0]
    rivals = [landmarks[i] for s, i in scored[1:] if s >= threshold and s > top - 3 and landmarks[i].name != landmarks[i0].name]
    if rivals:
        names = ", ".join([landmarks[i0].name] + [lm.name for lm in rivals[:5]])
        msg = f"'{query}' could mean several places ({names}); say which one"
        if on_ambiguous is not None:
            on_ambiguous(msg)
        return None
    return landmarks[i0]
