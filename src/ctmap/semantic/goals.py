"""Pass 3 of the offline reader (:mod:`.parser`) and the objective it settles on.

:class:`ObjectivePasses` is the part of the reader's state that reads what the route should
optimise: preferences ("prefer good signal over speed", "not too long", "both short and ..."), the
objective phrase tables (:data:`.phrases.OBJECTIVE_RES`, negations refused), "along the streets"
(a no-op with a note), the leftover clauses (:func:`.meaning.read_clause`: an objective in other
words, filler, or a refusal naming the clause), and finally one objective from all of it
(:meth:`ObjectivePasses._objective`: a signal floor means ``coverage``; contradictions refused).
It relies on the reader state's ``objectives``, ``threshold``, ``detour``, ``clauses``, ``notes``,
``negated``, ``soft_length``, ``both``, ``fail`` and ``_show`` / ``_landmark_words``.
"""

from __future__ import annotations

import re

from .meaning import AT_ONE_PLACE, CONTINUITY, HEDGE, read_clause
from .phrases import FIELD_OBJECTIVE, FILLER, MATTERS_MORE, NAMED_OBJECTIVE, NEG, OBJECTIVE_RES, OBJECTIVE_WORDS, PREFER_OVER, SOFT_LENGTH, STREETS_RE, UNSUPPORTED
from .request import DEFAULT_OBJECTIVE, DEFAULT_THRESHOLD_DBM


#: a signal objective said as a superlative ("the strongest signal"): the most signal, even said "all the way"
SUPERLATIVE_SIGNAL = re.compile(r"(?:strongest|best|highest|maximum|max|most|maximi[sz])")


class ObjectivePasses:
    """Mixin of the reader state: preferences, objectives, leftover clauses and the objective chosen."""

    # ------------------------------------------------------------ pass 3
    def extract_objectives(self, t: str) -> str:
        def named(m: re.Match) -> str:
            name = next(g for g in m.groups() if g).replace(" ", "-")
            if re.search(rf"\b{NEG}$", t[max(0, m.start() - 30):m.start()]):  # "not the coverage objective"
                self.fail(f"'{m.group(0)}' negated: say what the route should optimise")
            if name not in self.objectives:
                self.objectives.append(name)
            return " | "
        t = NAMED_OBJECTIVE.sub(named, t)
        for name, pat in OBJECTIVE_RES:
            given_up = []
            for m in list(pat.finditer(t)):
                before = t[max(0, m.start() - 30):m.start()]
                neg = re.search(rf"\b{NEG}$", before)
                if neg and re.search(r"\b(?:and|but|so|though|although|yet|while|because)\b", before[neg.start():]):
                    neg = None  # "no rush and no dead zones": the negator belongs to a part of its own
                if neg and not re.search(r"\b(?:not|never)\s+(?:only|just|merely|necessarily)\b", before):
                    # "I don't need the strongest signal, just quick": refused below unless another objective is asked
                    self.negated.append((f"{before.split()[-1]} ... {m.group(0)}", name))
                    given_up.append((m.start() - len(before) + neg.start(), m.end()))  # "avoid the fastest": no area
                    continue
                if neg:
                    self.fail(f"'{before.split()[-1]} ... {m.group(0)}': negated objectives are not understood; "
                              "say what the route should optimise")
                got = name
                clause = re.split(r"[,.;!?|]", t[:m.start()])[-1] + " " + re.split(r"[,.;!?|]", t[m.end():])[0]
                if name in ("inverse-signal", "coverage", "widest") and AT_ONE_PLACE.search(clause):
                    self.fail(f"'{m.group(0)} ... {AT_ONE_PLACE.search(clause).group(0)}': signal at one place is not "
                              "something CTMap plans for; ask for the route's signal")
                if name == "inverse-signal" and not SUPERLATIVE_SIGNAL.match(m.group(0)):
                    clause = re.split(r"[,.;!?|]", t[:m.start()])[-1] + " " + re.split(r"[,.;!?|]", t[m.end():])[0]
                    if CONTINUITY.search(clause):  # "strong signal all the way": a good signal without a break
                        got = "coverage"
                        self.notes.append(f"'{m.group(0)}' with '{CONTINUITY.search(clause).group(0)}': read as coverage")
                if got not in self.objectives:
                    self.objectives.append(got)
            for a, b in reversed(given_up):
                t = f"{t[:a]} | {t[b:]}"
            t = pat.sub(" | ", t)
        for m in FIELD_OBJECTIVE.finditer(t):  # "objective: fun": a field word whose value no table read
            if m.group(1) not in FILLER and m.group(1) not in ("default", "walking", "walk", "foot", "pedestrian"):
                self.fail(f"'{m.group(0)}': '{m.group(1)}' is not an objective CTMap knows; say shortest, inverse-signal "
                          "(strongest signal), coverage, widest, balanced or paper")
        # "it stutters at the weakest point": beside the widest objective, the point it raises (not "the weakest route")
        bad = next((m for m in UNSUPPORTED.finditer(t) if not ("widest" in self.objectives and re.fullmatch(
            r"(?:weakest|worst|poorest|lowest)(?:\s+(?:signal|coverage|reception))?", m.group(0)))), None)
        if bad:
            self.fail(f"'{bad.group(0)}' is not something CTMap plans for; ask for the strongest signal, the "
                      "shortest route, a signal floor (e.g. 'stay above -90 dBm') or a balance")
        return t

    def extract_preferences(self, t: str) -> str:
        """"prefer X over speed" (speed given up), "not too long" (length matters too), "both A and B"."""
        def over(m):
            self.notes.append(f"'{m.group(0)}': read as {m.group(1)!r}, the rest given up")
            return f" {m.group(1)} "
        t = PREFER_OVER.sub(over, t)

        def more(m):  # "speed matters more than signal": the first asked for, the second given up
            self.notes.append(f"'{m.group(0)}': read as {'the shortest route' if m.group('len') or m.group('len2') or m.group('len3') else 'the strongest signal'}")
            return " shortest " if m.group("len") or m.group("len2") or m.group("len3") else " strongest signal "
        t = MATTERS_MORE.sub(more, t)
        for m in list(SOFT_LENGTH.finditer(t)):
            self.soft_length = m.group(0)
        self.both = bool(re.search(r"\bboth\b", t))
        self.hedged = HEDGE.search(t).group(0) if HEDGE.search(t) else None
        # "strongest signal ... and shortest": two superlatives, which a detour limit does not reconcile
        self.superlative_signal = bool(re.search(r"\b(?:strongest|best|highest|maximum|max|maximi[sz]e)\s+(?:possible\s+)?(?:signal|reception|coverage|connection|bars)", t))
        return SOFT_LENGTH.sub(" | ", t)

    def extract_streets(self, t: str) -> str:
        """"along the streets" and the like: the route keeps to the street network (network mode) when the
        twin has one; on a twin without one, a note says the grid's walkable cells are used."""
        for m in list(STREETS_RE.finditer(t)):
            if getattr(self.twin, "has_network", False):
                self.mode = "network"
            else:
                self.notes.append(f"'{m.group(0)}': this map has no street network; the route uses its walkable cells")
        return STREETS_RE.sub(" | ", t)

    def read_clauses(self) -> None:
        """Each clause no phrase table placed: an objective in other words, filler, or a refusal naming it."""
        words_of_places = self._landmark_words()
        for words, after_place in self.clauses:
            shown = self._show(words)
            kind, obj, why = read_clause(words, FILLER, words_of_places, after_place=after_place,
                                         asked=frozenset(self.objectives) | ({"coverage"} if self.threshold is not None else set()))
            if kind == "unread":
                self.fail(f"did not understand '{shown}' ({why})")
            elif kind == "objective":
                if obj not in self.objectives:
                    self.objectives.append(obj)
                self.notes.append(f"'{shown}' {why}")
            elif kind == "negated":
                self.negated.append((shown, obj))
            else:
                self.notes.append(f"ignored '{shown}' (it names no place, number, objective or constraint)")
        for shown, obj in self.negated:
            if not self.objectives or obj in self.objectives:
                self.fail(f"'{shown}' says what the route should not be; say what it should optimise "
                          "(e.g. 'strongest signal' or 'shortest')")
            self.notes.append(f"'{shown}' (not {OBJECTIVE_WORDS[obj]}) agrees with the objective asked for")

    def _objective(self) -> tuple[str, list[str]]:
        objs = set(self.objectives)
        assumed: list[str] = []
        if objs == {"widest", "inverse-signal"}:  # "the bottleneck signal as high as possible": its signal words
            objs, self.objectives = {"widest"}, ["widest"]
        if "balanced" in objs and objs <= {"balanced", "inverse-signal", "shortest"}:  # "a mix of short and well covered"
            objs, self.objectives = {"balanced"}, ["balanced"]
        signal = objs and objs <= {"inverse-signal", "coverage"}
        if self.threshold is None and self.detour is None and (
                (self.soft_length and signal) or (self.both and objs == {"shortest", "inverse-signal"})):
            why = f"'{self.soft_length}'" if self.soft_length and signal else "'both' short and strong signal"
            return "balanced", [f"{why} with {' and '.join(OBJECTIVE_WORDS[o] for o in self.objectives)}: "
                                "read as a balance of length and signal"]
        if self.soft_length and not objs - {"shortest"} and self.detour is None:
            if not objs:
                self.fail(f"'{self.soft_length}': say how much longer is acceptable (e.g. 'at most 20% longer') "
                          "or what to optimise (e.g. 'balanced')")
        if self.threshold is not None:
            if objs - {"coverage", "inverse-signal", "shortest"}:
                self.fail("a signal floor together with " + " and ".join(OBJECTIVE_WORDS[o] for o in self.objectives)
                          + " is contradictory; ask for one")
            if self.detour is not None and "shortest" in objs:
                self.fail("'shortest' and a detour limit together are contradictory")
            return "coverage", assumed
        if len(objs) > 1 and "shortest" in objs and objs <= {"shortest", "inverse-signal", "coverage"} and self.detour is None \
                and getattr(self, "hedged", None) and not self.negated:
            # "reasonably short but well connected", "quick, with decent signal": a moderated ask beside another is a trade-off
            return "balanced", [f"'{self.hedged}' beside {' and '.join(OBJECTIVE_WORDS[o] for o in self.objectives)}: "
                                "read as a balance of length and signal"]
        if len(objs) == 2 and "shortest" in objs and objs & {"inverse-signal", "coverage"} and self.detour is not None and not self.negated \
                and not self.superlative_signal:
            # "quickest, but I can live with 10% more for better reception": the limit is how length is honoured
            sig = next(iter(objs - {"shortest"}))
            return sig, [f"the shortest route and {OBJECTIVE_WORDS[sig]} with a detour limit: read as {OBJECTIVE_WORDS[sig]} "
                         f"at most {self.detour * 100:g}% longer than the shortest route"] + assumed
        if len(objs) > 1 and "shortest" in objs and self.detour is not None:
            self.fail("a detour limit together with the shortest route is contradictory (asked for "
                      + " and ".join(OBJECTIVE_WORDS[o] for o in self.objectives) + " at once); say the strongest signal with the limit")
        if len(objs) > 1:
            if objs == {"coverage", "inverse-signal"}:
                return "coverage", [f"'avoid dead zones' uses the default signal floor {DEFAULT_THRESHOLD_DBM:g} dBm"]
            self.fail("asked for " + " and ".join(OBJECTIVE_WORDS[o] for o in self.objectives) + " at once; say "
                      "'balanced', or the strongest signal with a detour limit such as 'no more than 20% longer'")
        obj = next(iter(objs), None)
        if self.detour is not None and obj == "shortest":
            self.fail("a detour limit together with the shortest route is contradictory")
        if obj is None and self.both:  # "a bit of both": of what, is not said
            self.fail("'both' names no objectives; say which, e.g. 'both short and with good signal' or 'balanced'")
        if obj is None:
            assumed.append(f"no objective named; used the default ({DEFAULT_OBJECTIVE}: strongest signal)")
            return DEFAULT_OBJECTIVE, assumed
        if obj == "coverage":
            assumed.append(f"used the default signal floor {DEFAULT_THRESHOLD_DBM:g} dBm")
        return obj, assumed
