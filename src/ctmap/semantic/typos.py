"""A typo-tolerant word matcher for the reader's own vocabulary (objectives, constraints, via/avoid words).

People type fast: "stongest singal", "shortst", "recieve", "avoidng". Before the phrase tables of the
offline reader (:mod:`.parser`) run, :func:`correct_text` replaces each word that is one edit away
(Damerau-Levenshtein: one letter dropped, added, changed, or two neighbours swapped) from exactly one
word of :data:`TARGETS`, so the tables see "strongest signal". Rules that keep it from guessing:

- only words of 4+ letters against targets of 6+ letters, or of 5 letters when the typo left a letter
  out or swapped two ("nevr", "aviod"; :func:`correct_word`), so short words stay as typed ("fest" is not "fast", "fever" is
  not "never"); a 3-letter word only where the next word confirms a phrase ("ded zones", :data:`PAIRS`);
- never a word the reader knows (the vocabulary passed in: filler, cue words, place nouns), never a
  word of a landmark's name (those are matched by :mod:`.landmarks` with their own tolerance), never
  a real English word listed in :data:`REAL_WORDS` that is one edit from a target ("though" is not
  "through", "throughout" is not "throughput", "table" is not "stable");
- a word one edit from two targets is left as typed (ambiguous), unless both are of one word family
  (the same first four letters: "fastes" is "fastest" or "faster", read as the longer).

Each correction is returned, so the reader can say what it read ("read 'stongest' as 'strongest'").
"""

from __future__ import annotations

import re
from functools import lru_cache

#: the words worth correcting: the vocabulary of objectives, signal floors, detours, via points and areas to avoid
TARGETS = frozenset("""
strongest stronger strong signal signals reception coverage covered connection connectivity connected network
shortest shorter fastest faster quickest quicker quickly direct distance balance balanced balancing compromise
tradeoff reliable robust stable steady maximise maximize maximum maximising maximizing maximised maximized minimise
minimize minimum minimising minimizing weakest bottleneck outage outages dropout dropouts offline online interruption
interruptions uninterrupted disconnection disconnections strength quality excellent highest lowest avoid avoiding
avoids through passing bypass around above below least under never longer detour percent extra receive received
hurry dropping dropped buffering lagging freezing losing reachable throughput possible stopping reliability great
zones spots between towards starting destination
""".split())

#: real English words one edit away from a target (found by generating every one-edit variant of each
#: target, and of each cue word of :mod:`.meaning`, and keeping the dictionary words among them, checked by
#: hand); they are never read as typos ("ever" is not "never", "last" not "least", "talking" not "walking")
REAL_WORDS = frozenset("""
stranger string strings strongly wrong throng master table stables staple stead ready inline equality thorough
though ground round abound bounded lever newer sever logger receiver receivers suffering parsing logging closing
throughout signs shorten fester foster dialect detours bellow belong passion massing pausing hurray curry furry
harry higher slowest reached strange range polite robes trust steal steel extras extract relieve relieved deceive
deceived strengths length outrage greet treat trough fasten easter taster caster raster waster quicken cowered
hovered posing nosing hosing dosing cropped propped dropper drooped drooping cropping dripping shopping stooping
bagging tagging nagging sagging lugging breezing outrages longed linger deception strung blow east ever last lest
ones void avid retour batter bitter letter live pushing putting seed shot sort suffer talking work sorter loner
topping freeing sable aster pots staring starling startling
""".split()) - TARGETS

#: shorthand people type, read as its word (whole tokens only)
SHORTHAND = {"w/": "with", "w/o": "without", "thru": "through", "plz": "please", "pls": "please", "thx": "thanks",
             "frm": "from", "hw": "how", "u": "you", "ur": "your", "rn": "right now", "abt": "about", "b4": "before", "gud": "good"}
#: the words that may stand right before a number in a floor or a limit; a word one edit from one of them, in
#: that place, is read as it whatever the edit ("bellow -90 dBm" is "below", though "bellow" is a word)
COMPARATORS = ("above", "below", "under", "least", "over", "most", "within", "minimum", "maximum")
#: two-word phrases whose second word confirms a short first word typed one edit off ("ded zones")
PAIRS = {"zones": "dead", "zone": "dead", "spots": "dead", "spot": "dead"}


def edit1(a: str, b: str) -> str | None:
    """The one edit that turns ``a`` into ``b``: "drop" (``a`` lacks a letter of ``b``), "add" (``a`` has
    one more), "change" (one letter), "swap" (two neighbours), or None when they differ otherwise (or not)."""
    if a == b:
        return None
    la, lb = len(a), len(b)
    if abs(la - lb) > 1:
        return None
    if la == lb:
        diff = [i for i in range(la) if a[i] != b[i]]
        if len(diff) == 1:
            return "change"
        ok = len(diff) == 2 and diff[1] == diff[0] + 1 and a[diff[0]] == b[diff[1]] and a[diff[1]] == b[diff[0]]
        return "swap" if ok else None
    short, long_ = (a, b) if la < lb else (b, a)
    i = 0
    while i < len(short) and short[i] == long_[i]:
        i += 1
    if short[i:] != long_[i + 1:]:
        return None
    return "drop" if la < lb else "add"


def distance1(a: str, b: str) -> bool:
    """True when ``a`` and ``b`` differ by exactly one edit (drop, add, change a letter, or swap two neighbours)."""
    return edit1(a, b) is not None


def _doubled(word: str, target: str) -> bool:
    """``word`` is ``target`` with one of its letters typed twice ("avoiid", "unnder")."""
    return len(word) == len(target) + 1 and any(word[:i] + word[i + 1:] == target and word[i] == word[i - 1]
                                                for i in range(1, len(word)))


@lru_cache(maxsize=16384)
def _nearest(word: str, targets: frozenset) -> str | None:
    # a 5-letter target only for a letter left out, two swapped or one doubled ("nevr", "aviod", "avoiid"):
    # "fever" is a word of its own, not "never"
    hits = sorted((t for t in targets if len(t) >= 5 and (edit1(word, t) in (("drop", "add", "change", "swap")
                   if len(t) >= 6 else ("drop", "swap")) or _doubled(word, t))), key=lambda t: (-len(t), t))
    if len(hits) > 1 and len({t[:4] for t in hits}) == 1:  # one word family ("fastes": fastest or faster)
        return hits[0]
    return hits[0] if len(hits) == 1 else None


def correct_word(word: str, known=frozenset(), protected=frozenset(), targets: frozenset = TARGETS) -> str:
    """``word``, or the word of ``targets`` it is a one-edit typo of (see the module's rules)."""
    if len(word) < 4 or not word.isalpha() or word in targets or word in known or word in protected or word in REAL_WORDS:
        return word
    return _nearest(word, targets) or word


_WORD = re.compile(r"(?<![\w<'])[a-z][a-z']*[a-z](?![\w>])")


def correct_text(text: str, known=frozenset(), protected=frozenset()) -> tuple[str, list[tuple[str, str]]]:
    """``text`` (normalised) with every typo of a target replaced, and the (typed, read) pairs."""
    fixes: list[tuple[str, str]] = []

    def fix(m: re.Match) -> str:
        w = m.group(0)
        c = correct_word(w, known, protected)
        if c == w and w not in known and w not in protected and re.match(r"\s*[-+]?\d", text[m.end():]):
            hits = [t for t in COMPARATORS if edit1(w, t)]  # right before a number: "bellow -90", "abve -85"
            c = hits[0] if len(hits) == 1 and len(w) >= 4 else w
        if c == w and len(w) >= 3 and w not in known and w not in protected:  # "ded zones": the next word confirms
            nxt = re.match(r"\s+([a-z]+)", text[m.end():])
            want = PAIRS.get(nxt.group(1)) if nxt else None
            if want and distance1(w, want):
                c = want
        if c != w:
            fixes.append((w, c))
        return c
    return _WORD.sub(fix, text), fixes


def expand_shorthand(text: str) -> str:
    """"w/ best signal" -> "with best signal", "thru" -> "through", "atleast" -> "at least", "more then" ->
    "more than", "-90 dmb" -> "-90 dbm", "short-ish" -> "fairly short" (whole tokens of a normalised text)."""
    def rep(m: re.Match) -> str:
        w = m.group(0)
        return SHORTHAND.get(w) or w
    text = re.sub(r"(?<![\w/])(?:w/o|w/|thru|plz|pls|thx|frm|hw|u(?!\.)|ur|rn|abt|b4|gud)(?![\w/])", rep, text)
    text = re.sub(r"\batleast\b", "at least", re.sub(r"\batmost\b", "at most", text))
    text = re.sub(r"\b(more|less|longer|shorter|better|worse|higher|lower|stronger|weaker)\s+then\b", r"\1 than", text)
    text = re.sub(r"\b(short|quick|fast|direct|strong|good|decent)-?ish\b", r"fairly \1", text)  # "short-ish": a moderated ask
    text = re.sub(r"\b(lower|weaker|worse|less|higher|stronger|better|more)\s+as\b(?=\s*[-+]?\d)", r"\1 than", text)  # "lower as -90"
    text = re.sub(r"(\d\s*(?:%|percent))\s+more\s+long\b", r"\1 longer", text)  # "20 percent more long"
    return re.sub(r"(\d)\s*(?:dmb|dbn|dbms)\b", r"\1 dbm", text)
