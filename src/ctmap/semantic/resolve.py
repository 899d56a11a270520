"""Resolving the words of a route query to places: a point placeholder or a landmark of the twin.

Part of the offline reader (:mod:`.parser`): :class:`PlaceResolution` is the mixin of the reader's state that
turns a run of words into a :class:`Place` (a point of pass 1, or a landmark matched by name, alias or a
tolerant typo, :func:`.landmarks.match_landmark`), strips a landmark's kind words after its name ("Kinopalatsi
cinema"), and knows the words of the twin's names (a clause holding one may name a place). Rules that keep it
from guessing: a part of a name typed as common words is no place ("walk up" is not 'Wok Up'), nor a street's
name that only a longer name holds ("Mannerheimintie" is not its city bike station). It relies on the reader
state's ``twin``, ``points`` and ``fail``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .landmarks import ARTICLES, landmark_score, match_landmark, max_span_words, normalize
from .meaning import KNOWN_WORDS, PLACE_NOUNS
from .phrases import FILLER, PLACE_FILLER

_POINT = re.compile(r"<p\d+>")

#: words after a via place that say nothing more ("via Forum first", "via Stockmann on the way")
VIA_TAILS = {"first", "on the way", "along the way", "en route", "on my way", "on the way there", "too", "as well"}
TAIL_WORDS = {w for tail in VIA_TAILS for w in tail.split()}

#: words that may follow a landmark's name as its kind ("Kinopalatsi cinema", "the Three Smiths statue")
KIND_SYNONYMS = {"artwork": ("statue", "sculpture", "monument", "memorial"), "museum": ("gallery",),
                 "retail": ("store", "shop", "mall", "centre", "center"), "cinema": ("movies", "theatre", "theater"),
                 "train_station": ("station",), "bus_station": ("station", "terminal"), "cafe": ("coffee", "cafe"),
                 "university": ("campus",), "public": ("theatre", "theater", "library"), "theatre": ("theater",),
                 "hotel": ("hotel",), "restaurant": ("restaurant",), "pub": ("bar",), "bar": ("pub",),
                 "square": ("plaza", "courtyard", "piazza"), "park": ("garden", "gardens"), "garden": ("gardens", "park"),
                 "pedestrian_street": ("street", "walkway"), "railway": ("area", "tracks"), "water": ("lake", "pond")}
#: a word in the names of this many different places names none of them alone ("helsinki")
COMMON_IN_NAMES = 3
#: everyday English words of a query that a landmark's name may hold or be one edit from ("work" / 'Wok Up',
#: "friends" / 'Friends & Brgrs', "team" / 'Steam coffee', "east" / the east city bike station): alone they name
#: no landmark unless they are its whole name or alias
EVERYDAY = set("""work home office school class lecture lectures team friend friends family kids kid children people
group visit visitor visitors center centre campus drone robot grand world east west north south art party game
meeting lunch dinner breakfast brunch coffee juice burger pizza sushi food market garden trade think hi hello bye
city town old new big small little main central national public local royal golden green blue red black white
corner house place space spot point club steam mine yours ours there here""".split())
#: a street's name in Finnish or Swedish ("Mannerheimintie", "Centralgatan")
STREET_NAME = re.compile(r"[a-z]{3,}(?:katu|tie|kuja|polku|gatan|vagen|grand|vayla|raitti|bulevardi)$")
#: short words of English that name no place alone, though a place's name may hold one ("Wok Up")
PARTICLES = {"up", "down", "out", "off", "over", "back", "in", "on", "at", "by", "to", "go", "get", "away", "around", "about",
             "places", "zone", "zones", "area", "areas", "spots", "parts", "part", "stretch", "stretches", "section",
             "sections", "bits", "ways", "routes", "paths"}  # and words for parts of a walk ("avoid places where ...")
KIND_MODIFIERS = {"art", "department", "shopping", "main", "central", "city", "national", "movie"}



@dataclass
class Place:
    role: str | None  # "start", "end" or None (not yet assigned)
    point: tuple[float, float]
    label: str  # how it reads in messages
    landmark: str | None = None


class PlaceResolution:
    """Mixin of the reader state: words to places."""

    def _landmark_words(self) -> set[str]:
        """Distinctive words (5+ letters) of the landmarks' names: a clause holding one may name a place.
        A word in the names of :data:`COMMON_IN_NAMES` or more places ("helsinki") names none alone."""
        return self._name_words()[1]

    def _landmark_tokens(self) -> frozenset[str]:
        """Every word of the landmarks' names and aliases (never corrected as a typo)."""
        return self._name_words()[0]

    def _name_words(self) -> tuple[frozenset, set]:
        cache = getattr(self.twin, "_cache", None)
        key = ("reader-landmark-words", len(self.twin.landmarks) if self.twin is not None else 0)
        if isinstance(cache, dict) and key in cache:
            return cache[key]
        seen: dict[str, set] = {}
        whole = set()  # one-word names ("Ateneum"): a place whatever other names hold the word
        for lm in (self.twin.landmarks if self.twin is not None else []):
            for n in [lm.name, *lm.aliases]:
                ws = re.findall(r"[a-z0-9][a-z0-9'\-]*", normalize(n))
                whole.update(ws[1:] if ws[:1] == ["the"] and len(ws) == 2 else ws if len(ws) == 1 else ())
                for w in ws:
                    seen.setdefault(w, set()).add(normalize(lm.name))
        out = (frozenset(seen), {w for w, names in seen.items()
                                 if len(w) >= 5 and (len(names) < COMMON_IN_NAMES or w in whole)})
        if isinstance(cache, dict):
            cache[key] = out
        return out

    def _spans(self, words: list[str]):
        """``could(i, j)``: whether ``words[i:j]`` can be a place for :meth:`_resolve` (one point placeholder among
        place filler, or a run no longer than :func:`.landmarks.max_span_words` after its articles), so the searches
        over runs of words skip the rest in constant time each."""
        limit = max_span_words(self.twin.landmarks if self.twin is not None else []) + 1  # + a kind modifier ("main")
        ph, other, lead = [0], [0], [0] * (len(words) + 1)
        for w in words:
            p = bool(_POINT.fullmatch(w))
            ph.append(ph[-1] + p)
            other.append(other[-1] + (not p and w not in PLACE_FILLER))
        for i in range(len(words) - 1, -1, -1):
            lead[i] = lead[i + 1] + 1 if words[i] in ARTICLES else 0

        def could(i: int, j: int) -> bool:
            points = ph[j] - ph[i]
            if points:
                return points == 1 and other[j] == other[i]
            return j - i - min(lead[i], j - i) <= limit
        return could

    def _resolve_prefix(self, words: list[str]):
        """The longest prefix of ``words`` that is a place, and the remaining words."""
        could = self._spans(words)
        for n in range(len(words), 0, -1):
            if not could(0, n):
                continue
            amb: list[str] = []
            place = self._resolve(words[:n], ambiguous=amb.append)
            if amb:  # a part that could name several places: refused as such only when the rest says nothing
                if all(w in PLACE_FILLER or w in FILLER or w in TAIL_WORDS for w in self._strip_kind_any(words[n:])):
                    self.fail(amb[0])
                return None, words  # "Café Regatta": the whole is no known place (named so), not 'cafe' ambiguous
            if place is not None:
                rest = self._strip_kind(place.landmark, words[n:]) if place.landmark else words[n:]
                return place, rest
        return None, words

    def _strip_kind_any(self, rest: list[str]) -> list[str]:
        return [w for w in rest if w not in PLACE_NOUNS and w not in KIND_MODIFIERS]

    def _strip_kind(self, name: str, rest: list[str]) -> list[str]:
        """``rest`` without the landmark's kind word first ("the Porthania building", "Kinopalatsi cinema",
        "the Ateneum art museum")."""
        kinds = self._kind_words(name)
        if rest[:1] and rest[0] in kinds:
            return rest[1:]
        if len(rest) >= 2 and rest[0] in KIND_MODIFIERS and rest[1] in kinds:
            return rest[2:]
        return rest

    def _kind_words(self, name: str) -> set[str]:
        lm = next((x for x in self.twin.landmarks if x.name == name), None)
        kinds = set(re.split(r"[_;\s]+", lm.kind.lower())) if lm is not None and lm.kind else set()
        return {"building", "place", "entrance", "door", "doors", "area", "surroundings", "vicinity", "premises", "site", "block"} | kinds | {w for k in kinds for w in KIND_SYNONYMS.get(k, ())}

    def _resolve(self, words: list[str], strict: bool = False, ambiguous=None) -> Place | None:
        """A point placeholder (with place filler around it) or a landmark name, else None."""
        core = [w for w in words if w not in PLACE_FILLER]
        if len(core) == 1 and re.fullmatch(r"<p\d+>", core[0]):
            x, y, label = self.points[int(core[0][2:-1])]
            return Place(None, (x, y), label)
        if any(re.fullmatch(r"<p\d+>", w) for w in words):
            return None
        while words and words[0] in ARTICLES:
            words = words[1:]
        if not words or len(words) > max_span_words(self.twin.landmarks if self.twin is not None else []) + 1:
            return None
        if words[0] in KIND_MODIFIERS and len(words) > 1:  # "the main railway station": the name without "main"
            amb: list = []
            lm = match_landmark(" ".join(words), self.twin.landmarks if self.twin is not None else [],
                                threshold=99.0 if strict else 75.0, on_ambiguous=amb.append)
            if lm is None and not amb:
                return self._resolve(words[1:], strict, ambiguous)
        lm = match_landmark(" ".join(words), self.twin.landmarks if self.twin is not None else [],
                            threshold=99.0 if strict else 75.0, on_ambiguous=ambiguous or self.fail)
        if lm is None:
            return None
        score = landmark_score(" ".join(words), lm)
        if score < 99 and (
                all(len(w) <= 2 or w in PARTICLES or w in KNOWN_WORDS and w not in PLACE_NOUNS for w in words)
                or (len(words) == 1 and words[0] in EVERYDAY)
                or any(STREET_NAME.search(w) for w in words) or (score < 90 and all(w in PLACE_NOUNS for w in words))):
            # a part of a name typed as common words ("walk up" is not 'Wok Up', "to work" not 'Wok Up', "my friends"
            # not 'Friends & Brgrs'), a street's name that only a longer name holds ("Mannerheimintie" is the street,
            # not its city bike station), or a kind of place read as a typo of a name ("arena", "palace")
            return None
        return Place(None, (float(lm.cell_m[0]), float(lm.cell_m[1])), f"'{lm.name}'", landmark=lm.name)

    def _landmark_hint(self) -> str:
        lms = self.twin.landmarks if self.twin is not None else []
        if not lms:
            return "this twin has no named places; give coordinates in metres, e.g. (40, 60)"
        names = ", ".join(lm.name for lm in lms[:8])
        more = f" and {len(lms) - 8} more" if len(lms) > 8 else ""
        return f"known places include {names}{more}"
