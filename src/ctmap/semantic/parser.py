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

This module owns the passes (:func:`parse_query`; passes 1 and 2, points and constraints, in
:mod:`.quantities`; pass 3, objectives, in :mod:`.goals`); the phrase tables they apply are in
:mod:`.phrases`, the landmark-name matching (and :func:`normalize`) in :mod:`.landmarks`, the resolution of
words to places (points, landmarks and their kind words) in :mod:`.resolve`, and the role cues of free sentences
("X is where I'm headed", arrows, "Kappeli-Forum") in :mod:`.roles`.
"""

from __future__ import annotations

import re

from ..errors import NotUnderstood
from .landmarks import ARTICLES, landmark_area, landmark_areas, landmark_score, match_landmark, normalize  # noqa: F401  (re-export)
from .meaning import CLAUSE_SPLIT, KNOWN_WORDS, PLACE_NOUNS, says_something
from .phrases import (  # noqa: F401  (NUM: re-export)
    AVOID_RE,
    END_KW,
    FILLER,
    HARD_STOP,
    NUM,
    OBJECTIVE_WORDS,
    START_KW,
    SUPPORTED_NOT,
    VIA_RE,
)
from .goals import ObjectivePasses
from .typos import correct_text, expand_shorthand
from .quantities import QuantityPasses
from .request import RouteRequest
from .roles import arrows, joined_names, positional, role_cues
from .resolve import VIA_TAILS, Place as _Place, PlaceResolution


#: a description in brackets after a place ("Ateneum (the art museum)"): no number, no role or objective word
DESCRIPTION = re.compile(r"(?<=[a-z'])\s*\(\s*(?:the|a|an|my|our)\s+(?![^()]*(?:\d|\b(?:from|to|via|avoid|not|no|without|through|past|"
                         r"start|end|destination|origin|shortest|fastest|quickest|strongest|best|signal|reception|coverage)\b))[a-z' -]+\)")
#: verbs whose object is where one goes ("need Porthania")
GOAL_VERBS = {"need", "needs", "want", "wants", "reach", "reaching"}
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
    # how each word was written ("Linnanmäki" for 'linnanmaki'), so that a refusal quotes the user's spelling
    state.spellings = {n: w for w in re.findall(r"[^\W\d_][\w'\-]*", text) if " " not in (n := normalize(w)) and n != w}
    t, state.chain = arrows(text)  # "A -> B", "A ➡️ B", "A – B" (:mod:`.roles`)
    t, n_gt = re.subn(r"\s+>{1,2}\s+(?![-+]?\d)", " to ", t)  # "A > B" (not "> -90")
    state.chain = state.chain or n_gt >= 2  # "A > B > C"
    t = re.sub(r"\s*(?:>=|\u2265)\s*", " at least ", re.sub(r"\s*(?:<=|\u2264)\s*", " at most ", t))  # "RSS >= -90 dBm"
    t = normalize(re.sub(r">\s*(?=[-+]?\d)", " above ", re.sub(r"<\s*(?=[-+]?\d)", " under ", t)))
    t = state.read_words(t)
    t = role_cues(state.extract_points(t))  # points first: a role cue never splits one
    t = state.extract_constraints(t)
    t = state.extract_points_bare(t)
    t = state.extract_preferences(t)
    t = state.extract_objectives(t)
    t = state.extract_streets(t)
    state.assign_endpoints(t)
    return state.request()


class _State(QuantityPasses, ObjectivePasses, PlaceResolution):
    """Everything understood so far about one query (so errors can say what was understood)."""

    def __init__(self, twin):
        self.twin = twin
        self.points: list[tuple[float, float, str]] = []  # (x, y, label) by placeholder index
        self.threshold: float | None = None
        self.detour: float | None = None
        self.objectives: list[str] = []
        self.places: list[_Place] = []
        self.via: list[_Place] = []
        self.avoid: list[tuple[str, list]] = []  # (landmark name, polygon)
        self.clauses: list[tuple[list[str], bool]] = []  # (words no phrase table placed, right after a place)
        self.notes: list[str] = []
        self.spellings: dict[str, str] = {}  # a normalised word -> as the query wrote it (parse_query sets it)
        self.mode: str | None = None  # "network" when the words keep to the streets
        self.negated: list[tuple[str, str]] = []  # (clause, objective it negates)
        self.soft_length: str | None = None  # "not too long": length matters too
        self.both = False  # "both short and with good signal"
        self.chain = False  # "A -> B -> C": the places between the first and the last are via points
        self.latlon_like: list[str] = []  # pairs read as metres that would be a latitude/longitude near the map

    # ------------------------------------------------------------ messages
    def understood(self) -> str:
        parts = []
        for p in self.places:
            parts.append(f"{p.role or 'a place'} {p.label}")
        parts += [f"via {p.label}" for p in self.via] + [f"avoid '{n}'" for n in dict.fromkeys(n for n, _ in self.avoid)]
        if self.objectives:
            parts.append("objective " + " and ".join(OBJECTIVE_WORDS[o] for o in self.objectives))
        if self.threshold is not None:
            parts.append(f"signal floor {self.threshold:g} dBm")
        if self.detour is not None:
            parts.append(f"at most {self.detour * 100:g}% longer than the shortest route")
        return "; ".join(parts) if parts else "nothing yet"

    def fail(self, problem: str):
        raise NotUnderstood(f"{problem} (understood so far: {self.understood()})", understood=self.understood())

    # ------------------------------------------------------------ pass 0
    def read_words(self, t: str) -> str:
        """Shorthand ("w/", "thru") and typos of the reader's vocabulary ("stongest singal") read as their
        words (:mod:`.typos`), a description in brackets after a place dropped, and "from"
        before a verb ("keep my stream from buffering") kept from reading as the start."""
        t = expand_shorthand(t)
        t, fixes = correct_text(t, known=KNOWN_WORDS, protected=self._landmark_tokens())
        self.notes += [f"read '{a}' as '{b}'" for a, b in dict(fixes).items()]
        t = DESCRIPTION.sub(" ", t)
        names = self._landmark_tokens()  # "kinopalatsi 2 porthania": a texting "2" between a word and a place's word
        t = re.sub(r"(?<=[a-z]) 2 (?=([a-z][a-z'\-]*))", lambda m: " to " if m.group(1) in names else m.group(0), t)
        lms = self.twin.landmarks if self.twin is not None else []
        t = joined_names(t, self._landmark_tokens(), lambda w: match_landmark(w, lms, threshold=99.0) is not None)
        t = re.sub(r"\b(?:over|across|down|on|all the way|the rest of the way)\s+to\b", " to ", t)  # "over to the theatre"
        places = self._landmark_tokens()
        return re.sub(r"\bfrom\s+([a-z]+ing)\b", lambda m: m.group(0) if m.group(1) in places else f" against {m.group(1)}", t)

    # ------------------------------------------------------------ pass 4
    def assign_endpoints(self, t: str) -> None:
        t = re.sub(r"\b(want|wants|need|needs|like|have|has|how|trying|try|able|wish|plan|planning|afford|prefer|hope|"
                   r"hoping|love|going|got|ought|supposed|meant|mean|important|essential|nice|got|willing|happy|ready|"
                   r"prepared|glad|fine|okay|ok|allowed|about|used|due|able|likely|unlikely|liable|apt|bound)\s+to\b", r"\1", t)
        t = re.sub(r"\bto\s+(me|us|you|him|her|them)\b", r"for \1", t)  # "it matters to me": no destination
        t = re.sub(r"\b(listen(?:ing)?|talk(?:ing)?|speak(?:ing)?|chat(?:ting)?|connected|tethered|paired|hooked up|according|"
                   r"thanks|compared|due|related|prior)\s+to\b", r"\1 with", t)  # "listening to a podcast": no destination
        # "streaming to my hearing aids", "casting to our headsets": where the data goes, not where the walk does
        t = re.sub(r"\b(stream(?:s|ing)?|send(?:s|ing)?|upload(?:s|ing)?|cast(?:s|ing)?|broadcast(?:s|ing)?|sync(?:s|ing)?|transmit(?:s|ting)?|"
                   r"beam(?:s|ing)?|mirror(?:s|ing)?)\s+to\s+(?=(?:my|our|his|her|their|your)\b)", r"\1 with ", t)
        t = re.sub(r"\bto\s+(?=(?:never|not|always|ever|still|also|really)\s+[a-z])", " ", t)  # "the signal to never get weak"
        t = re.sub(r"\bto\s+(?=(?:walk|go|get|head|travel|stroll|wander|come|navigate|move)\s+(?:to|from|towards?)\b)", " ", t)  # "the best way to walk to X"
        t = re.sub(r"\bto\s+(?=(?:keep|stay|remain|be|have|avoid|work|run|play|continue|last|drop|fail|cut|die|break|lag|"
                   r"buffer|freeze|disconnect|stall|glitch)\b)", " ", t)  # "the stream to keep going"
        for w in SUPPORTED_NOT:
            if re.search(rf"\b{re.escape(w)}\b", t):
                self.fail(f"'{w}': round trips are not supported; ask for one route from a start to a destination "
                          "(via points and areas to avoid are: 'via X', 'avoid Y')")
        t = AVOID_RE.sub(" avoid ", t)
        # "kaivotalo -> kappeli, no aleksanterinkatu": "no" and a place's whole name, a clause of its own, is an area to avoid
        t = re.sub(r"(^|[,;.!?|(]\s*)no\s+([a-z][a-z0-9'\- ]*?)\s*(?=[,;.!?|)]|$)",
                   lambda m: f"{m.group(1)}avoid {m.group(2)} " if self._exact_place(m.group(2).split()) == "place" else m.group(0), t)
        # "without going along A or through B": "or" keeps the avoid going (not a via point)
        t = re.sub(r"\b(avoid\s+[^,.;!?|]*?\s+(?:or|nor))\s+(?:through|past|via|across|along|by|into|near)\b", r"\1 ", t)
        t = _comma_lists(VIA_RE.sub(" via ", t))
        tokens = re.findall(r"<p\d+>|[-+]?\d+(?:\.\d+)?(?![a-z0-9])|[a-z0-9][a-z0-9'\-]*|[,.;!?:|()%]", t)
        segments = _segments(tokens)
        if all(r is None for r, _ in segments):  # no role word: two places in the order written (:func:`.roles.positional`)
            tokens, pair = positional(tokens, self._exact_place)
            if pair:
                self.notes.append(f"no role word: read '{self._show(pair[0].split())}' as the start and '{self._show(pair[1].split())}' as the destination, in the order written")
                segments = _segments(tokens)
        # a role word with nothing but filler after it ("my connection to | drop", "my phone to get the | on the way"
        # once the objective is read) where the same role is given a place elsewhere says nothing; one that ends
        # the query ("Forum to Kappeli to") is a query cut short
        if tokens and tokens[-1] in ("to", "from", "via", "towards", "toward") or tokens[-2:-1] in (["to"], ["from"], ["via"]) and tokens[-1] in ".!?":
            self.fail(f"the query ends with '{[w for w in tokens if w not in '.!?'][-1]}' and nothing after it; the place it "
                      "leads to is missing (destination or start not complete)")
        segments = [(r, w) for r, w in segments if r not in ("start", "end") or any(x not in FILLER for x in w)
                    or not any(r2 == r and any(x not in FILLER for x in w2) for r2, w2 in segments)]
        leftovers: list[str] = []
        for k, (role, words) in enumerate(segments):
            if role == "between":
                self._between(words)
            elif role in ("via", "avoid"):
                self._waypoints(role, words)
            elif role is None and words[:1] == ["then"] and k and segments[k - 1][0] == "via":
                rest = words[1:]  # "stop at Stockmann, then Sokos, finishing at Forum" ("then straight to Forum": no via)
                while rest and rest[0] in ("straight", "directly", "right", "on", "onward", "onwards"):
                    rest = rest[1:]
                if rest:
                    self._waypoints("via", rest)
            elif role is None:
                # a place right before "to" ("the station to the library") is the start (unless one is given)
                # (a clause of filler between them, "Kinopalatsi, please, from Forum", says nothing)
                nxt = [r for r, w in segments[k + 1:] if r not in (None, "via", "avoid") or r is None and any(x not in FILLER for x in w)]
                next_role = nxt[0] if nxt else None
                if next_role == "end" and any(r == "start" for r, _ in segments):
                    next_role = None
                # ... and a place opening the query right before "from" ("Carlton from Kaivotalo") the destination
                no_end = all(r != "end" for r, _ in segments)
                role = "start" if next_role == "end" else "end" if next_role == "start" and k == 0 and no_end else None
                self._unroled(words, leftovers, role, to_end=no_end)
            else:
                self._roled(role, words)
        self.clauses += [c for c in leftovers if c]
        self.read_clauses()
        unassigned = [p for p in self.places if p.role is None]
        if unassigned:
            self.fail(f"{', '.join(p.label for p in unassigned)}: not clear whether start or destination; "
                      "say 'from ... to ...'")
        ends = [p for p in self.places if p.role == "end"]
        for p in [p for i, p in enumerate(ends) if any(q.point == p.point for q in ends[:i])]:  # "... then on to Kappeli"
            self.places.remove(p)  # the destination said again is one destination
            ends.remove(p)
        if len(ends) > 1 and (re.search(r"\bthen\b", t) or self.chain):  # "from A to B and then to C": B is a via point
            for p in ends[:-1]:
                p.role = None
                self.places.remove(p)
            self.via = ends[:-1] + self.via
        for role in ("start", "end"):
            n = sum(p.role == role for p in self.places)
            if n > 1:
                self.fail(f"more than one {role} given ({', '.join(p.label for p in self.places if p.role == role)})")

    def _exact_place(self, words: list[str]) -> str | None:
        """"place" when ``words`` name one place exactly (a point, or a landmark's whole name or alias), "ambiguous"
        when they could name several, else None."""
        if words[0] in FILLER and not re.fullmatch(r"<p\d+>", words[0]) and words[0] not in ARTICLES:
            return None
        amb: list[str] = []
        got = self._resolve(words, strict=True, ambiguous=amb.append)
        return "ambiguous" if amb else "place" if got is not None else None

    def _show(self, words: list[str]) -> str:
        """Words as the user wrote them (placeholders shown as their points)."""
        return " ".join(self.points[int(w[2:-1])][2] if re.fullmatch(r"<p\d+>", w) else self.spellings.get(w, w) for w in words)

    def _roled(self, role: str, words: list[str]) -> None:
        place, rest = self._resolve_prefix(words)
        what = "start" if role == "start" else "destination"
        if place is None:
            here = [w for w in words if w in ("here", "there", "somewhere", "anywhere")]
            if here:  # "from here": where that is, the reader cannot know
                self.fail(f"the {what} '{here[0]}' is not a place the reader can locate; name it (a known place or a point)")
            if not words or all(w in FILLER for w in words):
                self.fail(f"the {what} is missing or not a known place or point")
            while len(words) > 1 and words[-1] in FILLER:  # "Linnanmäki please": the place asked for, not the politeness
                words = words[:-1]
            self.fail(f"the {what} '{self._show(words)}' is not a point or a known place "
                      f"({self._landmark_hint()})")
        self._no_other_place(place, rest, what)
        place.role = role
        self.places.append(place)
        lead = next((k for k, w in enumerate(rest) if w not in ("and", "so", "i", "we", "but")), len(rest))
        if role == "start" and rest[lead:lead + 1] and rest[lead] in GOAL_VERBS:  # "at X and need Y": Y is where I go
            goal, tail = self._resolve_prefix(rest[lead + 1:])
            if goal is not None and not says_something(tail, FILLER):
                goal.role, rest = "end", []
                self.places.append(goal)
        if says_something(rest, FILLER):
            self.clauses.append((rest, True))

    def _no_plural_kind(self, role: str, words: list[str]) -> None:
        """"avoid parks", "via any squares": every place of a kind is not something the reader plans for."""
        core = [w for w in words if w not in ("the", "any", "all", "every", "of", "a", "an")]
        if len(core) == 1 and core[0].endswith("s") and core[0][:-1] in PLACE_NOUNS:
            self.fail(f"'{role} {' '.join(words)}': every {core[0][:-1]} at once is not supported; name one "
                      f"(e.g. '{role} <its name>')")

    def _no_other_place(self, place: _Place, rest: list[str], what: str) -> None:
        """A place noun right after a name ("Kaisaniemi park" read as 'Scandic Kaisaniemi' + "park") is another place."""
        if place.landmark and rest and rest[0] in PLACE_NOUNS:
            self.fail(f"the {what} '{place.label.strip(chr(39))} {rest[0]}' is not a known place (the nearest name is "
                      f"{place.label}; {self._landmark_hint()})")

    def _unroled(self, words: list[str], leftovers: list, role: str | None, to_end: bool = False) -> None:
        # the longest suffix that is a place; the words before it are a clause (filler, an objective ...)
        could = self._spans(words)  # runs too long to be a place are skipped, so this is linear in the words
        after: list[str] = []  # a clause after the place, opened by a connector
        for i in range(len(words)):
            suffix = words[i:]
            if all(w in FILLER for w in suffix):
                break
            # a place in a phrase with no role word must be named exactly ("the station", not "tourist")
            place = self._resolve(suffix, strict=role is None) if could(i, len(words)) else None
            for n in range(len(suffix) - 1, 0, -1):  # "Stockmann department store", "Kappeli please": the name
                if place is not None:                   # and its kind, or words that say nothing
                    break
                if not could(i, i + n):
                    continue
                p = self._resolve(suffix[:n], strict=role is None)
                if p is not None and p.landmark:
                    tail = self._strip_kind(p.landmark, suffix[n:])
                    if all(w in FILLER for w in tail):
                        place = p
                    elif tail[0] in CLAUSE_SPLIT:  # "demo at Think Corner and walking over": the place, then a clause
                        place, after = p, tail
                    break  # a shorter run inside a name that matched is not the place ("Think" of "Think Corner")
            if place is not None:
                # "need Porthania", "want Kappeli": the place wanted is the destination (when none is named)
                place.role = "end" if role is None and to_end and i and words[i - 1] in GOAL_VERBS else role
                self.places.append(place)
                if says_something(words[:i], FILLER):
                    leftovers.append((words[:i], False))
                if after and says_something(after, FILLER):
                    leftovers.append((after, False))
                return
        if says_something(words, FILLER):
            leftovers.append((words, False))

    def _waypoints(self, role: str, words: list[str]) -> None:
        """'via A and B' / 'avoid A and B': places in order (via: points or landmarks; avoid: landmarks)."""
        what = "via point" if role == "via" else "area to avoid"
        parts, cur = [], []
        seps = ("and", "then", "&", "also") + (("or", "nor") if role == "avoid" else ())  # "avoid A or B": neither
        while len(words) > 1 and words[-1] in seps + ("but",):  # "via Stockmann and | avoid Forum"
            words = words[:-1]
        for w in words:
            if w in seps:
                if cur or not parts:  # "and then": one separator
                    parts.append(cur)
                cur = []
            else:
                cur.append(w)
        parts.append(cur)
        if parts and parts[0][:1] in (["both"], ["either"]):  # "avoiding both A and B"
            parts[0] = parts[0][1:]
        for k, part in enumerate(parts):
            part = _strip_leads(part)  # "stay off A and out of B", "avoid A or through B"
            if role == "via" and k and len(part) > 1 and part[0] in ("at", "by"):  # "stopping at A and then at B"
                part = part[1:]
            if k and all(w in FILLER for w in part):  # "avoid Kaivopiha and keep | ": the list ended at the first place
                continue
            self._no_plural_kind(role, part)
            place, rest = self._resolve_prefix(part)
            if place is None:
                if not part or all(w in FILLER for w in part):
                    self.fail(f"'{role}' must be followed by a known place (the {what} is missing)")
                self.fail(f"the {what} '{self._show(part)}' is not a point or a known place ({self._landmark_hint()})")
            self._no_other_place(place, rest, what)
            if role == "via" and " ".join(rest) in VIA_TAILS:  # "via Forum first", "stop by Stockmann on the way"
                rest = []
            if role == "via":
                self.via.append(place)
            else:
                lm = next((x for x in self.twin.landmarks if x.name == place.landmark), None) if place.landmark else None
                if lm is None:
                    self.fail(f"'avoid {place.label}': name a place to avoid (a building, square or park), not a point")
                self.avoid += [(lm.name, poly) for poly in landmark_areas(self.twin, lm)]  # an area: one per part
            if says_something(rest, FILLER):
                self.clauses.append((rest, True))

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

    # ------------------------------------------------------------ result
    def request(self) -> RouteRequest:
        start = [p for p in self.places if p.role == "start"]
        end = [p for p in self.places if p.role == "end"]
        missing = [w for w, lst in (("the start (say 'from ...')", start), ("the destination (say 'to ...')", end)) if not lst]
        if missing:
            self.fail("missing " + " and ".join(missing))
        s, e = start[0], end[0]
        if self.latlon_like and any(lbl.startswith("lat ") for _, _, lbl in self.points):  # "from 60.17, 24.94 to 61.0, 25.0"
            self.fail(f"'{self.latlon_like[0]}' beside a latitude/longitude reads as one too, but it is not on this map; "
                      "give a point on the map (local metres in brackets, or a latitude/longitude on it)")
        if abs(s.point[0] - e.point[0]) < 1e-9 and abs(s.point[1] - e.point[1]) < 1e-9:
            self.fail("the start and the destination are the same place")
        if len(self.via) == 1 and self.via[0].point in (s.point, e.point):  # "from Forum to Kappeli via Kappeli"
            self.fail(f"the via point {self.via[0].label} is the {'start' if self.via[0].point == s.point else 'destination'} "
                      "itself; name a place to pass on the way")
        avoided = {n for n, _ in self.avoid}
        for p in [s, e] + self.via:  # "from Forum to Kappeli avoiding Kappeli": never a guess at which was meant
            if p.landmark in avoided:
                what = "start" if p is s else "destination" if p is e else "via point"
                self.fail(f"'{p.landmark}' is both the {what} and an area to avoid, which is contradictory")
        objective, assumed = self._objective()
        landmarks = {p.role: p.landmark for p in (s, e) if p.landmark}
        return RouteRequest(start=s.point, end=e.point, objective=objective, threshold_dbm=self.threshold,
                            max_detour=self.detour, landmarks=landmarks, via=[p.point for p in self.via],
                            avoid=[{"name": n, "polygon": poly} for n, poly in self.avoid],
                            mode=self.mode, assumed=assumed + self.notes)

#: words that may open a part of a via/avoid list after its first ("stay off A and out of B")
LEADS = {"through", "past", "along", "across", "around", "near", "off", "via", "into", "going", "walking", "passing",
         "crossing", "entering", "over", "down"}
LEADS2 = {("out", "of"), ("away", "from"), ("clear", "of")}


def _strip_leads(part: list[str]) -> list[str]:
    while len(part) > 1 and (part[0] in LEADS or tuple(part[:2]) in LEADS2):
        part = part[2:] if tuple(part[:2]) in LEADS2 else part[1:]
    return part


def _comma_lists(t: str) -> str:
    """"avoid A, B and C" -> "avoid A and B and C": a list of short names after via/avoid, ended by "and"
    (or "via A, then B")."""
    def join(m: re.Match) -> str:
        body = m.group(2).rstrip(" ,")
        pieces = [p.strip() for p in body.split(",")]
        role_words = set(START_KW + END_KW + ["via", "avoid", "between"])
        last = f" {pieces[-1]} " if len(pieces) > 1 else ""
        if (" and " not in last and not last.startswith(" then ") or any(not p or len(p.split()) > 5 for p in pieces)
                or any(w in role_words for p in pieces for w in p.split())):
            return m.group(0)
        return f"{m.group(1)} " + " and ".join(pieces) + m.group(2)[len(body):]
    return re.sub(r"\b(via|avoid)\s+([^.;!?|]+)", join, t)


def _segments(tokens: list[str]) -> list[tuple[str | None, list[str]]]:
    """Split tokens into (role, words) segments at role keywords and hard stops."""
    kws = sorted([(k.split(), "start") for k in START_KW] + [(k.split(), "end") for k in END_KW]
                 + [(["between"], "between"), (["via"], "via"), (["avoid"], "avoid")], key=lambda kv: -len(kv[0]))
    segs: list[list] = [[None, []]]
    i = 0
    while i < len(tokens):
        tok = tokens[i]
        if tok in HARD_STOP:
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
