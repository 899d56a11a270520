"""Landmark names: the tolerant matching of words to the twin's landmarks, and text normalisation.

:func:`match_landmark` finds the landmark a run of words names (its name, an alias, or its kind;
case, accents and small typos tolerated; a unique word such as "the station" is enough; an
ambiguous name is reported, never guessed). :func:`normalize` is the text form every reader of
queries works on (the offline parser and the LLM provider's checks).
"""

from __future__ import annotations

import re
import unicodedata
from bisect import bisect_left, bisect_right
from functools import lru_cache

from rapidfuzz import fuzz
from shapely.geometry import Point, shape

from .meaning import PLACE_NOUNS
from .typos import edit1

ARTICLES = {"the", "a", "an", "my", "our"}


def normalize(text: str) -> str:
    """Lower case, accents removed, dashes and quotes unified, spaces collapsed."""
    t = unicodedata.normalize("NFKD", str(text))
    t = "".join(c for c in t if not unicodedata.combining(c))
    t = t.replace("\u2212", "-").replace("\u2013", "-").replace("\u2014", " - ").replace("\u2019", "'")
    t = t.replace("\u2018", "'").replace("\u201c", '"').replace("\u201d", '"').replace("<", " ").replace(">", " ")
    t = t.lower().replace('"', " ")
    return re.sub(r"\s+", " ", t).strip()


def _tokens(s: str) -> list[str]:
    return list(_tokens_cached(str(s)))


@lru_cache(maxsize=16384)
def _tokens_cached(s: str) -> tuple[str, ...]:
    return tuple(re.findall(r"[a-z0-9][a-z0-9']*", normalize(s).replace("_", " ")))  # "Kaisa-talo": kaisa, talo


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
        else:  # a typo leaves letters out more than it adds them: "stokman" is 'Stockmann', "unicorn" is not "union"
            best = max((fuzz.ratio(w, n) for n in name if -2 <= len(w) - len(n) <= 1), default=0.0)
        if best < 80:
            return 0.0
        total += best
    return total / len(cand)


def _in_order(cand: list[str], name: list[str]) -> bool:
    """Whether the words of ``cand`` occur in ``name`` one after another, in order (each word its best match)."""
    if len(cand) <= 1:
        return True
    pos = [max(range(len(name)), key=lambda j: fuzz.ratio(w, name[j])) for w in cand]
    return all(b == a + 1 for a, b in zip(pos, pos[1:]))


#: Finnish (and Swedish) generic words of place names and their English forms: "Hotelli Torni" is also
#: "Hotel Torni", "Kaupungin kirjasto" also "Kaupungin library" (whole words only)
ENGLISH_WORDS = {"hotelli": "hotel", "hotell": "hotel", "ravintola": "restaurant", "kahvila": "cafe", "museo": "museum",
                 "kirkko": "church", "kirjasto": "library", "teatteri": "theatre", "asema": "station", "puisto": "park",
                 "aukio": "square", "tori": "square", "katu": "street", "yliopisto": "university",
                 "tuomiokirkko": "cathedral", "kauppahalli": "market hall", "tavaratalo": "department store",
                 "vanha": "old", "uusi": "new", "ylioppilastalo": "student house", "kauppakeskus": "shopping centre",
                 "rautatieasema": "railway station", "pääkirjasto": "main library", "paakirjasto": "main library",
                 "kansallisteatteri": "national theatre", "kansallismuseo": "national museum"}


@lru_cache(maxsize=16384)
def _english(name: str) -> str | None:
    words = name.split()
    if not any(w.lower() in ENGLISH_WORDS for w in words):
        return None
    return " ".join(ENGLISH_WORDS.get(w.lower(), w) for w in words)


def _with_english(name: str, aliases) -> list[str]:
    """A landmark's names and aliases, each followed by its English form when it has Finnish generic words."""
    out = []
    for n in [name, *aliases]:
        out.append(n)
        e = _english(n)
        if e is not None:
            out.append(e)
    return out


def landmark_score(query: str, lm) -> float:
    """How well ``query`` names landmark ``lm`` (0..100): its name, aliases, or its kind."""
    q = _tokens(query)
    while q and q[0] in ARTICLES:
        q = q[1:]
    if not q:
        return 0.0
    best = 0.0
    for name in _with_english(lm.name, lm.aliases):
        n = _tokens(name)
        while n and n[0] in ARTICLES:
            n = n[1:]
        if q == n or "".join(q).replace("-", "") == "".join(n).replace("-", ""):  # "kaisa talo" = "Kaisa-talo"
            return 100.0
        whole = fuzz.ratio(" ".join(q), " ".join(n)) if len(" ".join(q)) >= 5 else 0.0
        if whole >= 92:  # a typo across the whole name ("centralstation"); "building a/b" stay apart (90)
            best = max(best, whole * 0.99)
        elif len(q) == 1 == len(n) and len(q[0]) >= 6 and q[0].isalpha() and edit1(q[0], n[0]):
            best = max(best, 92.0)  # one edit of a one-word name, two letters swapped too ("porthaina")
        if not (len(q) == 1 and q[0] in PLACE_NOUNS):  # "the park" is no name for "Kids Park" (its kind may be)
            # words of the name ("the station"); in the name's order, one after another ("university main building"
            # in "Helsinki University main building") a little ahead of the same words in another order
            ts = _token_score(q, n)
            if ts > best:
                best = max(best, ts * (0.95 if _in_order(q, n) else 0.92))
    kind = _tokens(lm.kind or "")
    if kind and _token_score(q, kind) > 0:
        best = max(best, _token_score(q, kind) * 0.9)
    return best


#: how close (points) a rival may score to a best match of only part of a name (< 91) before the name is ambiguous
FUZZY_WINDOW = 8.0

#: a run of words longer than the landmarks' longest name, alias or kind (in words) by more than this names no
#: landmark (room for a name typed with a word split in two): so a long query is read in time linear in its length
SPAN_SLACK = 2

#: counts of :func:`match_landmark`'s work: runs of words matched ("spans") and landmarks scored against them
STATS = {"spans": 0, "scored": 0}


class _NameIndex:
    """The landmarks' names by word, joined form and length: which landmarks a run of words could score above 0 for
    in :func:`landmark_score` (every other scores 0), so a match scores a few candidates, not every landmark."""

    def __init__(self, landmarks):
        self.landmarks, self.n = landmarks, len(landmarks)
        self.by_word: dict[str, set[int]] = {}
        self.joined: dict[str, set[int]] = {}
        self.lengths: list[tuple[int, int]] = []
        self.one_word: dict[int, set[int]] = {}  # one-word names by their length
        self.max_words = 1
        self.near: dict[str, frozenset[int]] = {}
        for i, lm in enumerate(landmarks):
            for name in _with_english(lm.name, lm.aliases):
                n = _tokens(name)
                while n and n[0] in ARTICLES:
                    n = n[1:]
                for w in n:
                    self.by_word.setdefault(w, set()).add(i)
                self.joined.setdefault("".join(n).replace("-", ""), set()).add(i)
                self.lengths.append((len(" ".join(n)), " ".join(n), i))
                if len(n) == 1:
                    self.one_word.setdefault(len(n[0]), set()).add(i)
                self.max_words = max(self.max_words, len(n))
            kind = _tokens(lm.kind or "")
            for w in kind:
                self.by_word.setdefault(w, set()).add(i)
            self.max_words = max(self.max_words, len(kind))
        self.lengths.sort()
        self.length_keys = [lb for lb, _, _ in self.lengths]

    def _matches(self, w: str) -> frozenset[int]:
        """Landmarks with a word that ``w`` matches as :func:`_token_score` does (exactly when short, else ratio >= 80)."""
        if w not in self.near:
            if len(w) <= 3 or w.isdigit():
                got = set(self.by_word.get(w, ()))
            else:
                got = set().union(*(ids for t, ids in self.by_word.items() if -2 <= len(w) - len(t) <= 1 and fuzz.ratio(w, t) >= 80))
            self.near[w] = frozenset(got)
        return self.near[w]

    def candidates(self, q: list[str]) -> set[int]:
        if not q or len(q) > self.max_words + SPAN_SLACK:
            return set()
        got = set(self.joined.get("".join(q).replace("-", ""), ()))
        words = set.intersection(*(set(self._matches(w)) for w in q))
        got |= words
        qs = " ".join(q)
        la = len(qs)
        if la >= 5:  # a whole-name typo (ratio >= 92, which needs |la - lb| <= 0.08 (la + lb))
            lo, hi = bisect_left(self.length_keys, la * 0.83), bisect_right(self.length_keys, la * 1.2 + 1)
            got |= {i for _, ns, i in self.lengths[lo:hi] if fuzz.ratio(qs, ns, score_cutoff=91.5)}
        if len(q) == 1 and len(q[0]) >= 6:  # one edit of a one-word name: a length one apart at most
            for k in (len(q[0]) - 1, len(q[0]), len(q[0]) + 1):
                got |= self.one_word.get(k, set())
        return got


_INDEXES: list[tuple[tuple[int, ...], _NameIndex]] = []


def _index(landmarks) -> _NameIndex:
    """The name index of ``landmarks``, built once per sequence of landmark objects: keyed by the objects
    themselves (the index holds them, so no id is reused), a landmark added, removed or replaced, in place or
    in a copy of the list, gets a new index, and the same landmarks in a new list reuse the old one."""
    key = tuple(map(id, landmarks))
    for k, idx in _INDEXES:
        if k == key:
            return idx
    idx = _NameIndex(landmarks)
    _INDEXES.insert(0, (key, idx))
    del _INDEXES[8:]
    return idx


def max_span_words(landmarks) -> int:
    """The most words a run may have and still name one of ``landmarks`` (:data:`SPAN_SLACK`)."""
    return _index(landmarks).max_words + SPAN_SLACK


def match_landmark(query: str, landmarks, *, threshold: float = 75.0, on_ambiguous=None):
    """The landmark that ``query`` names, or None.

    Scores the landmarks that could match (:class:`_NameIndex`; a run of more words than
    :func:`max_span_words` matches none) with :func:`landmark_score`; returns the best when it reaches
    ``threshold`` and no other landmark scores within 3 points of it (within :data:`FUZZY_WINDOW`
    when the best matches only part of a name, below 91). When several do, calls
    ``on_ambiguous(message)`` (which should raise) or returns None.
    """
    if not isinstance(landmarks, list):
        landmarks = list(landmarks)
    q = _tokens(query)
    while q and q[0] in ARTICLES:
        q = q[1:]
    cands = _index(landmarks).candidates(q)  # every other landmark scores 0 (or the run is too long to be a name)
    STATS["spans"] += 1
    STATS["scored"] += len(cands)
    scored = sorted(((landmark_score(query, landmarks[i]), i) for i in cands), reverse=True)
    if not scored or scored[0][0] < threshold:
        return None
    top, i0 = scored[0]
    # a typo-level best (a part of a name, below a whole-name typo's 91) cannot tell close rivals apart: "the Esplanade" is as
    # much Esplanadi (the park) as Cafe Esplanad, so a rival within FUZZY_WINDOW of it makes the name ambiguous
    window = 3 if top >= 91 else FUZZY_WINDOW
    rivals = [landmarks[i] for s, i in scored[1:] if s >= threshold and s > top - window and landmarks[i].name != landmarks[i0].name]
    if rivals:  # "stokman": 'Stockmann' and 'Stockmann Roof' alike; a query of one name's length names the one that is only it
        group = [landmarks[i0]] + rivals
        n_query = len(_tokens(normalize(query)))
        short = [lm for lm in group if len(_tokens(normalize(lm.name))) == n_query]
        if len(short) == 1 and all(set(_tokens(normalize(short[0].name))) < set(_tokens(normalize(lm.name)))
                                   for lm in group if lm is not short[0]):
            return short[0]
    if rivals:
        names = ", ".join([landmarks[i0].name] + [lm.name for lm in rivals[:5]])
        msg = f"'{query}' could mean several places ({names}); say which one"
        if on_ambiguous is not None:
            on_ambiguous(msg)
        return None
    return landmarks[i0]


#: an area to avoid named by a landmark: its own outline when it is an area (a park, a square:
#: ``Landmark.area_m``, :mod:`ctmap.twin.areas`); else its building footprint grown by AVOID_BUFFER_M when
#: the twin holds the footprint around the landmark's point, else a disc of AVOID_RADIUS_M around that point
AVOID_BUFFER_M = 10.0
AVOID_RADIUS_M = 30.0


def landmark_areas(twin, lm) -> list[list[tuple[float, float]]]:
    """The polygons (x, y vertices in metres) that "avoid <landmark>" keeps the route out of (one or more)."""
    rings = getattr(lm, "area_m", None)
    if rings:
        return [[(round(float(x), 2), round(float(y), 2)) for x, y in r] for r in rings if len(r) >= 3]
    return [landmark_area(twin, lm)]


def landmark_area(twin, lm) -> list[tuple[float, float]]:
    """The polygon (x, y vertices in metres) that "avoid <landmark>" keeps out of (an area's largest part)."""
    rings = getattr(lm, "area_m", None)
    if rings:
        return landmark_areas(twin, lm)[0]
    p = Point(float(lm.position_m[0]), float(lm.position_m[1]))
    area = None
    try:
        feats = twin.buildings_geojson().get("features", []) if twin is not None else []
    except (OSError, ValueError, AttributeError):
        feats = []
    for f in feats:
        try:
            g = shape(f["geometry"])
        except (KeyError, TypeError, ValueError):
            continue
        if g.geom_type in ("Polygon", "MultiPolygon") and g.covers(p):
            area = g.buffer(AVOID_BUFFER_M, quad_segs=2)
            break
    if area is None:
        area = p.buffer(AVOID_RADIUS_M, quad_segs=4)
    if area.geom_type == "MultiPolygon":
        area = max(area.geoms, key=lambda g: g.area)
    return [(round(float(x), 2), round(float(y), 2)) for x, y in list(area.exterior.coords)[:-1]]
