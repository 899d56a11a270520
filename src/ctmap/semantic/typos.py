"""A typo-tolerant word matcher for the reader's own vocabulary (objectives, constraints, via/avoid words).

People type fast: "stongest singal", "shortst", "recieve", "avoidng". Before the phrase tables of the
offline reader (:mod:`.parser`) run, :func:`correct_text` replaces each word that is one edit away
(Damerau-Levenshtein: one letter dropped, added, changed, or two neighbours swapped) from exactly one
word of :data:`TARGETS`, so the tables see "strongest signal". Rules that keep it from guessing:

- only words of 4+ letters against targets of 5+ letters (:func:`correct_word`), so short words stay
  as typed ("fest" is not "fast", "ded" is not "dead");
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
""".split())

#: real English words one edit away from a target (found by generating every one-edit variant of each
#: target and keeping the dictionary words among them); they are never read as typos
REAL_WORDS = frozenset("""
stranger string strings strongly wrong throng master table stables staple stead ready inline equality thorough
though ground round abound bounded lever newer sever logger receiver receivers suffering parsing logging closing
throughout signs shorten fester foster dialect detours bellow belong passion massing pausing hurray curry furry
harry higher slowest reached strange range polite robes trust steal steel extras extract relieve relieved deceive
deceived strengths length outrage greet treat
""".split()) - TARGETS

#: shorthand people type, read as its word (whole tokens only)
SHORTHAND = {"w/": "with", "w/o": "without", "thru": "through", "plz": "please", "pls": "please", "thx": "thanks",
             "frm": "from"}
#: two-word phrases whose second word confirms a short first word typed one edit off ("ded zones")
PAIRS = {"zones": "dead", "zone": "dead", "spots": "dead", "spot": "dead"}


def distance1(a: str, b: str) -> bool:
    """True when ``a`` and ``b`` differ by exactly one edit (drop, add, change a letter, or swap two neighbours)."""
    if a == b:
        return False
    la, lb = len(a), len(b)
    if abs(la - lb) > 1:
        return False
    if la == lb:
        diff = [i for i in range(la) if a[i] != b[i]]
        if len(diff) == 1:
            return True
        return len(diff) == 2 and diff[1] == diff[0] + 1 and a[diff[0]] == b[diff[1]] and a[diff[1]] == b[diff[0]]
    if la > lb:
        a, b = b, a  # a is the shorter
    i = 0
    while i < len(a) and a[i] == b[i]:
        i += 1
    return a[i:] == b[i + 1:]


@lru_cache(maxsize=16384)
def _nearest(word: str, targets: frozenset) -> str | None:
    hits = sorted((t for t in targets if len(t) >= 5 and distance1(word, t)), key=lambda t: (-len(t), t))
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
    """"w/ best signal" -> "with best signal", "thru" -> "through" (whole tokens of a normalised text)."""
    def rep(m: re.Match) -> str:
        w = m.group(0)
        return SHORTHAND.get(w) or w
    return re.sub(r"(?<![\w/])(?:w/o|w/|thru|plz|pls|thx|frm)(?![\w/])", rep, text)
