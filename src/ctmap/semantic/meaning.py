"""Reading what a leftover clause of a query means: an objective in other words, filler, or unread.

The offline reader (:mod:`.parser`) first applies its phrase tables; the words it could not place
are handed here clause by clause. :func:`read_clause` decides, in this order:

1. **unread**: the clause holds a number, a unit, a place-like noun ("harbour", "zoo"), a constraint
   CTMap does not plan for ("stairs", "traffic lights") or a word close to a landmark's name: the
   query says something the reader cannot honour, so it refuses, naming the clause;
2. **objective**: the clause carries a cue of an objective (signal, reception, connection, speed,
   dead spots ...; one-edit typos corrected against that vocabulary, :mod:`.typos`). Its meaning is
   read by the sentence-embedding model (:func:`embedder`) as the objective whose prototype
   phrases are nearest (cosine >= :data:`THRESHOLD`, ahead of the runner-up by :data:`MARGIN`);
   when the cue words themselves vote for one objective and the model names another, or the model is
   unsure, the clause is unread (refused). Without the model (not installed, or
   ``CTMAP_EMBEDDINGS=0``) the cue words' vote decides alone (documented fallback);
3. **filler**: no cue, no number, no place: "for my XR headset", "I'm in a hurry" (a cue, so 2),
   "thanks!" are ignored, with a note.

The model is WordLlama (``wordllama`` on PyPI, MIT licence, 19 MB wheel with its 256-dimension
``l2_supercat`` weights and tokenizer inside): loaded offline from the package's own files (no
download) once per process, with the prototypes' embeddings cached.
"""

from __future__ import annotations

import os
import re
from functools import lru_cache

import numpy as np

from .phrases import FILLER, PLACE_FILLER
from .typos import correct_word

#: calibrated on the development set (tests/data/parser_dev.jsonl): the model's pick counts when its
#: cosine is >= THRESHOLD and ahead of the runner-up by MARGIN (every accepted dev pick was right; the
#: lowest was 0.47, margin 0.11); between the two signal objectives (strongest signal / no dead
#: zones), which static embeddings confuse, its pick (to decide, or to veto the clause's words) must
#: lead by MARGIN_SIGNAL (the largest margin of a wrong dev pick between them was 0.24)
THRESHOLD = 0.45
MARGIN = 0.08
MARGIN_SIGNAL = 0.25
SIGNAL_PAIR = {"inverse-signal", "coverage"}
SIGNAL_OBJECTIVES = {"inverse-signal", "coverage", "widest"}

PROTOTYPES = {
    "inverse-signal": ["strongest signal", "best reception", "maximize received signal strength", "good coverage",
                       "high signal power", "full bars on my phone", "reliable strong connection"],
    "coverage": ["avoid dead zones", "fewest dead spots", "do not lose connection", "never drop the signal",
                 "stay connected the whole way", "no signal outages", "where my phone works",
                 "never offline", "always online", "uninterrupted coverage", "keep the connection stable",
                 "least risk of losing my connection", "the signal never gets weak"],
    "shortest": ["shortest route", "as fast as possible", "quickest way", "i am in a hurry", "least walking distance",
                 "asap"],
    "balanced": ["balance distance and signal", "trade off length against signal", "a compromise between distance and reception"],
    "widest": ["maximise the weakest signal", "the best worst-case signal", "keep the weakest point strong"],
}

VOTES = {
    "shortest": "fast faster fastest quick quicker quickest quickly hurry hurrying rush rushing rushed asap late soon direct short shorter "
                "snappy pronto swift swiftly promptly brisk briskly rapidly "
                "shortest speed speedy rapid hurried distance",
    "coverage": "dead no-go drop drops dropping dropout dropouts lose losing lost offline online connected disconnect cutting alive "
                "die dies dying died risk risky riskiest risks "
                "disconnected disconnection disconnections cut cuts outage outages gap gaps hole holes interruption "
                "interruptions interrupted uninterrupted continuous works working dropped stable steady reachable "
                "unreachable reachability service loss losses no-signal consistent consistently seamless unbroken",
    "inverse-signal": "strong stronger strongest best good great excellent high higher highest max maximum maximize "
                      "maximise maximizing maximising maximized maximised top top-notch reliable robust bars power full better "
                      "buffering buffer lagging lag throughput bandwidth powerful",
    "balanced": "balance balanced trade tradeoff trade-off compromise mix weigh weight weighted weighting equally evenly half",
    "widest": "weakest worst worst-case bottleneck",
}
VOTE = {w: obj for obj, ws in VOTES.items() for w in ws.split()}
#: coverage cues that are about a connection only with one in the clause ("lose my connection", not "I'm lost")
NEEDS_OBJECT = set("lose losing lost drop drops dropping dropped cut cuts cutting works working die dies dying died".split())
DROPS = set("drop drops dropping dropped cut cuts cutting die dies dying died".split())
#: risk words are about the link only with one in the clause ("the least risky route for my call"; "a risky
#: route" alone may mean traffic or crime, which CTMap does not plan for)
NEEDS_OBJECT |= set("risk risky riskiest risks".split())
#: words that close one part of a clause and open another ("I'm in a hurry so don't go crazy ..."): a
#: negator negates the cues of its own part only
CLAUSE_SPLIT = set("so but and though although yet because while whereas however".split())
#: a clause with one of each, no table having read it, is a detour limit in words the tables do not know
MULTIPLIERS = set("twice double triple thrice times half".split())
LENGTH_WORDS = set("long longer far further farther detour distance length".split())
#: a moderated ask ("reasonably short", "fairly quick", "decent signal"): beside a second objective the
#: query asks for a trade-off of the two (the balanced objective), not for either alone
HEDGE = re.compile(r"\b(?:(?:reasonably|fairly|pretty|quite|relatively|somewhat|moderately|decently|acceptably|kind of|sort of|kinda|"
                   r"sorta|more or less|not too)\s+(?:well[- ])?(?:short|quick|fast|direct|connected|covered|strong|good)|"
                   r"(?:roughly|nearly|almost|approximately|close to|more or less)\s+(?:the\s+)?(?:shortest|quickest|fastest|most direct)|"
                   r"(?:mostly|mainly|largely|primarily)\s+(?:short|quick|fast|direct)|(?:some|a bit of|a little|at least some)\s+"
                   r"(?:signal|reception|coverage|connectivity|bars)|"
                   r"(?:kind of|sort of|kinda|sorta|a bit|a little|somewhat|slightly)\s+(?:in\s+a\s+)?(?:rush|hurry|hurried|rushed|pressed for time)|"
                   r"(?:decent|okay|ok|acceptable|adequate|reasonable|passable|fair|usable|half-decent)\s+(?:\w+\s+)?"
                   r"(?:signal|reception|coverage|connection|connectivity|bars|network)|(?:decently|acceptably|adequately|reasonably)"
                   r"[- ](?:connected|covered)|(?:signal|reception|coverage|connection|bars)\s+(?:is|stays|remains|being|still)\s+(?:still\s+)?"
                   r"(?:decent|okay|ok|acceptable|adequate|reasonable|usable|fine|alright|passable))\b")
#: words of indifference: negated beside a signal word ("not fussed about signal") they give the signal up
INDIFFERENT = set("fussed bothered concerned worried fussy picky care caring important matter matters priority needed necessary essential".split())
#: "works best", "connects better": a degree of working (the strongest signal), not working at all (coverage)
WORKS_BEST = re.compile(r"\b(?:works?|working|connects?|performs?)\s+(?:the\s+)?(best|better|strongest)\b")
#: signal asked for at one place of the walk only ("good coverage at the end", "when I arrive")
AT_ONE_PLACE = re.compile(r"\b(?:at the (?:end|destination|start|finish|beginning)|when (?:i|we) (?:arrive|get there|get in)|on arrival|once (?:i'm|i am|we're) there)\b")
#: words saying the signal is weak: a clause with one and no ask ("the reception might get patchy") remarks, it asks nothing
WEAKNESS = set("weak weaker patchy spotty poor bad flaky shaky dodgy terrible awful unusable crap rubbish".split())
#: length said not to matter ("don't care if it's longer", "even if it's a detour"): a negated ask for the shortest
LENGTH_OK = re.compile(r"\b(?:(?:don'?t|do not|doesn'?t|does not|won'?t|wouldn'?t|never)\s+(?:really\s+)?(?:care|mind)\s+(?:if|that|whether|about)?\s*|"
                       r"even\s+if\s+|no matter\s+(?:if\s+)?)(?:it'?s|it is|it gets|it'?ll be|it takes|the (?:route|walk|path) is|i walk|we walk|"
                       r"i have to walk|walking)?\s*(?:a\s+)?(?:(?:bit|little|lot)\s+|much\s+|somewhat\s+|way\s+)?(?:longer|further|farther|"
                       r"a detour|more|extra|how (?:long|far))\b(?:\s+(?:walk|route|path|way|detour|distance|walking))?")
GENERIC = set("signal signals reception coverage connection connectivity network cellular data internet "
              "wifi 5g 4g 3g lte strength rss rssi rsrp radio bars covered link uplink downlink".split())
#: what a connection is for ("my phone", "for my XR headset"): it says who asks, not what to optimise
DEVICES = set("""phone phones mobile cellphone smartphone iphone android smartwatch watch tablet ipad laptop headset
glasses hotspot tracker device devices receive received""".split())
#: words that may open a clause of its own after a place ("to Kappeli for my headset"); any other word
#: right after a place may be the rest of its name ("to the Kaisa talo"), so such a clause is not filler
CONNECTORS = set("""for with while so because as and i i'm im i'd my we we're our please pls thanks thank but in on
using keeping staying stay keep that which where since cause to by via if when just also asap whichever whatever
however ok okay thx cheers now right today tonight tomorrow morning afternoon evening night later again at
throughout during this around noon midnight along whose whilst although though unless provided is was would will
should can could must ideally preferably next afterwards after""".split())
#: common words one edit away from a cue word that are not its typos ("the whole walk" is not "hole")
NOT_TYPOS = set("whole while walk hold holds told lose close loss lost cost dear deal bard bare".split()) - set(VOTE)
CUE_VOCAB = frozenset(set(VOTE) | GENERIC)
#: saying that signal matters ("reception is key", "5G matters to me") asks for the strongest signal;
#: these words vote only next to a word about signal
IMPORTANCE = set("""matters matter important importance key priority prioritise prioritize first care lots plenty
more quality decent solid rely essential crucial vital focus need needs needed require requires want wants prefer
prefers preferred preferring favour favor optimise optimize optimising optimizing optimised optimized""".split())
#: a clause asking to optimise something ("minimum travel time") is never filler: if its words name no
#: objective the reader knows, it refuses rather than fall back to the default objective
OPTIMISE = set("""minimum minimal min maximum max fewest least most minimise minimize minimising minimizing maximise
maximize maximising maximizing optimise optimize optimal prioritise prioritize reduce lowest highest""".split())
#: phrases voting for the shortest route
SHORT_PHRASES = re.compile(r"\b(?:(?:minimi[sz]e|minimi[sz]ing|reduce|reducing|cut down on|not much)\s+(?:the\s+)?(?:walking|distance)|"
                           r"(?:minimal|minimum|min|least|less|little|short)\s+(?:(?:amount|amounts|bit)\s+of\s+)?(?:walking|distance|travel(?:\s+time)?|time|"
                           r"journey(?:\s+time)?|trip(?:\s+time)?)|(?:travel|walking|journey|trip)\s+time)\b"
                           r"(?!\s+(?:offline|without|with no|out of|below|under|disconnected|in dead|on weak|with weak))")
#: asking for signal without a break along the whole way is the coverage objective
CONTINUITY = re.compile(r"\b(?:(?:all|the whole|the entire)\s+(?:the\s+)?(?:way|time|route|trip|walk)|all along|everywhere|"
                        r"at all times|always|throughout|constantly|(?:stay|stays|staying|hold|holds|holding|keep|keeps) up"
                        r"|(?:stay|stays|staying|remain|remains|remaining)\s+(?:strong|good|solid|high|decent|stable|usable|reliable)"
                        r"|(?:keep|keeps|keeping)\s+(?:going|running|working|playing|streaming)"
                        r"|(?:keep|keeps|keeping|hold|holds|holding)\s+(?:my|the|our|your)\s+(?:signal|bars|connection|"
                        r"reception|network|data|internet|coverage)\s+up"
                        # "keep my stream going", "keep the call up": what is kept is read by the words around it
                        r"|(?:keep|keeps|keeping|hold|holds|holding)\s+(?:(?:my|the|our|your|his|her|their|it|this|that)\s+)?(?:[a-z]+\s+){0,2}?"
                        r"(?:up|going|running|working|alive|live|connected|stable|smooth|uninterrupted|flowing)(?:\s+all)?)\b")
#: "make it pretty", "keep the walk interesting": a wish for the route (read only when its words are known)
MAKE_IT = re.compile(r"\b(?:make|keep|keeps|making|keeping)\s+(?:it|the\s+(?:route|walk|path|trip|way))\s+(?!up\b|going\b|coming\b)[a-z]")
EVERY_STEP = re.compile(r"\b(?:at\s+)?(?:every|each)\s+(?:single\s+)?step(?:\s+of\s+the\s+way)?\b")
SELF_DESCRIPTION = re.compile(r"(?:i'm|im|i am|we're|we are|as)\s+(?:a|an|just a|just an)\s+[a-z]+(?:\s+[a-z]+)?$")
NEGATORS = {"no", "not", "never", "don't", "dont", "without", "isn't", "doesn't", "won't", "nothing"}
#: what a negated clause may say and still ask nothing ("I don't mind", "no worries")
NEGATED_HARMLESS = set("""mind care worries worry problem problems rush idea sure bother know knowing understand
remember familiar pressure""".split())
#: words after which a landmark-like word describes, never names ("a friend", "my network")
DESCRIBERS = {"a", "an", "my", "our", "your", "his", "her", "their"}
UNITS = set("m metre metres meter meters km kilometre kilometres mile miles feet ft yard yards minute minutes min mins "
            "second seconds sec secs hour hours h hr hrs step steps block blocks db dbm percent %".split())
PLACE_NOUNS = set("""station museum park square street road avenue lane library church cathedral chapel hall hotel
building market cafe café restaurant bar pub university theatre theater office bank tower bridge harbour harbor port
stop plaza mall centre center gate shop store school hospital zoo aquarium beach wheel monument statue memorial
stadium airport terminal metro tram bus ferry island garden gardens corner entrance exit courtyard parking kiosk
house palace embassy cinema casino pharmacy clinic streets roads squares parks stations buildings museums shops
stores cafes pubs restaurants hotels bridges sea lake river waterfront shore seaside coast bay pier marina quay
beachfront promenade fountain playground cemetery castle fortress lighthouse temple mosque synagogue opera arena
gym pool supermarket grocery apartment home hostel motel parliament hall halls tunnel underpass crossroads
junction roundabout district neighbourhood neighborhood suburb downtown water""".split())
#: words ranking routes by what CTMap does not plan for ("the closest route", "a safer way"): refused by name
RANKS = set("""closer nearer easier simpler safer quieter nicer prettier greener flatter cheaper calmer brighter
wider narrower busier livelier shadier drier warmer cooler""".split())
SUPERLATIVE = re.compile(r"[a-z]{3,}(?:est|iest)")
#: words ending in -est that rank nothing
NOT_SUPERLATIVE = set("""interest interested request requested forest honest modest contest suggest suggested protest
harvest invest digest arrest attest manifest conquest earnest inquest midwest northwest southwest northeast southeast
guest guests quest chest west east rest test nest pest vest zest crest lest jest celebest""".split())
#: what one does with a connection ("stream video the whole way": connected all the way is coverage)
ACTIVITY = set("stream streaming video videos call calls calling zoom facetime meeting meetings download downloading "
               "upload uploading browsing gaming livestream livestreaming podcast music text texting message messages "
               "messaging chat chatting whatsapp email emails emailing navigation navigating maps teams reporting tracking "
               "syncing sending transmitting logging recording broadcasting".split())
#: words of quality next to a signal word ("decent signal"): a wish for signal
QUALITY = set("good great decent solid strong reliable excellent ok okay fine reasonable acceptable best better high".split())
#: the ways a walk takes in general ("take the best-covered streets"): no place of their own in a clause
WAYS = {"streets", "roads", "sidewalks", "pavements"}
CONSTRAINTS = set("""stairs steps turns turn traffic lights light crossing crossings hills hill slope slopes uphill
downhill crowd crowds crowded lit lighting safe safest safety shade shady indoor indoors outdoor rain dry
wheelchair accessible accessibility stroller pram bike bikes biking bicycle cycling cycle ebike e-bike scooter e-scooter escooter
moped motorbike motorcycle skateboard rollerblades segway car drive driving taxi noise quiet quietest
scenic view views cheap toll tolls elevator lift escalator ramp ramps sheltered shelter roofed cover efficient dark unlit well-lit
efficiently economical""".split())

POSSESSIVE = {"my", "our", "his", "her", "their"}
#: words before a number that make it a quantity or a place, not a device's model ("my route 5")
NOT_DEVICE = PLACE_NOUNS | CONSTRAINTS | UNITS | set("route routes path way walk bus tram line platform gate exit "
                                                     "floor level room stop number no bar bars battery percent".split())
#: words naming a method: a clause holding one is never filler
METHOD_WORDS = {"paper", "papers", "algorithm", "algorithms", "dijkstra", "a*", "astar"}
ROUTE_NOUNS = {"route", "routes", "path", "paths", "way", "walk", "option", "itinerary"}
#: "a connected cane", "my networked watch": an adjective of the device, not a wish for the route
DEVICE_ADJ = re.compile(r"\b(a|an|my|our|his|her|their)\s+(?:internet[- ]|network[- ]|always[- ])?(?:connected|networked|online|smart)\s+"
                        r"(?!(?:route|routes|path|paths|way|walk|option|itinerary|all|the|whole|trip|journey)\b)(?=[a-z])")
#: every word the reader has a use for (never read as a typo of another: :mod:`.typos`)
KNOWN_WORDS = frozenset(set(VOTE) | GENERIC | DEVICES | CONNECTORS | NOT_TYPOS | IMPORTANCE | OPTIMISE | UNITS | PLACE_NOUNS
                        | ACTIVITY | QUALITY | WAYS | CONSTRAINTS | METHOD_WORDS | NEGATORS | NEGATED_HARMLESS | FILLER | PLACE_FILLER)


def _enabled() -> bool:
    return os.environ.get("CTMAP_EMBEDDINGS", "1").strip().lower() not in ("0", "false", "no", "off")


@lru_cache(maxsize=1)
def _load():
    try:
        from pathlib import Path

        import wordllama

        model = wordllama.WordLlama.load(cache_dir=Path(wordllama.__file__).parent, disable_download=True)
    except Exception:  # noqa: BLE001  (any failure to load means: use the rules)
        return None
    protos = {k: _unit(model.embed(v)) for k, v in PROTOTYPES.items()}
    return model, protos


def embedder():
    """(model, prototype embeddings) or None when the model is unavailable or disabled."""
    return _load() if _enabled() else None


def _unit(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)


def similarities(text: str) -> dict[str, float] | None:
    """Cosine of ``text`` to each objective's nearest prototype, or None without the model."""
    e = embedder()
    if e is None:
        return None
    model, protos = e
    v = _unit(model.embed([text]))[0]
    return {k: float(np.max(p @ v)) for k, p in protos.items()}


def correct(word: str) -> str:
    """``word`` or the cue word it is a one-edit typo of (:func:`.typos.correct_word`)."""
    return correct_word(word, known=NOT_TYPOS, targets=CUE_VOCAB)


def says_something(words: list[str], filler: set[str]) -> bool:
    """Whether a run of words needs reading: a word that is not filler, or filler words that together ask
    for signal all the way ("keeping 5G the whole way": each word filler, the clause the coverage objective)."""
    if any(w not in filler for w in words):
        return True
    joined = " ".join(words)
    return any(w in GENERIC for w in words) and bool(CONTINUITY.search(joined) or EVERY_STEP.search(joined))


def read_clause(words: list[str], filler: set[str], landmark_words: set[str], *,
                after_place: bool = False, asked=frozenset()) -> tuple[str, str | None, str]:
    """What a clause (its normalised words) means: ``(kind, objective, why)``.

    ``kind`` is ``"unread"`` (refuse; ``why`` names the problem), ``"objective"`` (``objective`` set;
    ``why`` says how it was read), ``"negated"`` (a negated cue of ``objective``: "no hurry") or
    ``"filler"``. ``filler`` are the words that say nothing on their own, ``landmark_words`` the
    words of the twin's landmark names (a clause close to one may be an unread place).
    ``after_place``: the clause follows a place in the same phrase, so without a cue and without a
    connector first (:data:`CONNECTORS`) it may be the rest of the place's name: unread.
    ``asked``: the objectives the query's phrases named already; a clause that only mentions signal
    ("where reception is", after "strongest") restates a signal objective among them (filler).
    """
    joined = " ".join(words)
    ok = LENGTH_OK.search(joined)
    if ok and (ok.start() > 0 or ok.end() < len(joined)):
        rest = (joined[:ok.start()] + " " + joined[ok.end():]).split()
        if says_something(rest, filler):
            kind, obj, why = read_clause(rest, filler, landmark_words, after_place=False, asked=asked)
            if kind == "objective" and obj in SIGNAL_OBJECTIVES:  # the length given up for the signal asked
                return kind, obj, f"{why}; '{ok.group(0)}': length does not matter"
            if kind != "filler":
                return "unread", None, f"'{ok.group(0)}' beside '{' '.join(rest)}'"
        return "negated", "shortest", "length said not to matter"
    if WORKS_BEST.search(joined):  # "where my phone works best": how well it works is the signal's strength
        words = WORKS_BEST.sub(r"\1 signal", joined).split()
        joined = " ".join(words)
    if DEVICE_ADJ.search(joined):  # "a connected cane": what the device is, not how the route should be
        words = DEVICE_ADJ.sub(r"\1 ", joined).split()
        joined = " ".join(words)
    if EVERY_STEP.search(joined):  # "coverage at every step": all the way (not a unit)
        words = EVERY_STEP.sub("all the way", joined).split()
    # "my Pixel 8", "with my Quest 3 on": a model number of the asker's device names no quantity
    words = [w for k, w in enumerate(words) if not (k >= 2 and re.fullmatch(r"\d{1,2}", w) and words[k - 2] in POSSESSIVE
                                                     and words[k - 1].isalpha() and words[k - 1] not in NOT_DEVICE
                                                     and (k + 1 == len(words) or words[k + 1] not in UNITS))]
    core = [w for w in words if w not in filler]
    for w in core:
        if re.fullmatch(r"<p\d+>|[-+]?\d+(?:\.\d+)?|.*\d.*", w) and w not in GENERIC:  # "4g" is a word
            return "unread", None, "a number or point"
        if w in UNITS:
            return "unread", None, f"the unit '{w}'"
        if w in PLACE_NOUNS and w not in WAYS:
            return "unread", None, f"'{w}' looks like a place"
        if (w in METHOD_WORDS or w.removesuffix("'s").removesuffix("'") in METHOD_WORDS) and "paper" not in asked and not (asked and w in ("dijkstra", "a*", "astar")):  # "Dijkstra on the inverse-signal cost": the search  # "the paper is great": the paper's method named in a way the tables do not read
            return "unread", None, f"'{w}': to use the paper's method say 'Algorithm 1 of the paper'"
        if "widest" in asked and w in ("weakest", "worst", "lowest"):  # "it stutters at the weakest point": why the widest is asked
            continue
        if w in CONSTRAINTS or w in RANKS or (SUPERLATIVE.fullmatch(w) and w not in NOT_SUPERLATIVE | OPTIMISE and w not in VOTE):
            return "unread", None, f"'{w}' is not something CTMap plans for"  # "the closest route", "the easiest way"
    for w, nxt in zip(words, words[1:]):  # "a flat route", "the green way": a kind of route CTMap does not plan
        if nxt in ROUTE_NOUNS and w not in filler and w not in KNOWN_WORDS and correct(w) == w and w.isalpha():
            return "unread", None, f"'{w} {nxt}' describes the route in a way CTMap does not plan for"
    fixed = [correct(w) for w in words]
    if AT_ONE_PLACE.search(" ".join(fixed)) and any(w in GENERIC for w in fixed):  # "good coverage at the end": one place
        return "unread", None, f"'{AT_ONE_PLACE.search(' '.join(fixed)).group(0)}': signal at one place is not something CTMap plans for; ask for the route's signal"
    # losing, dropping, cutting out: of a connection, a call, a stream or the one who asks ("I'm lost" is not)
    objects = any(w in GENERIC or w in ACTIVITY or w in DEVICES or w in ("me", "us", "out") for w in fixed)  # "whatever works": no
    # "keep it from dropping", "don't let it cut out": what drops, cuts out or dies is the link spoken of ("if it works": no)
    it_drops = "it" in fixed and any(w in DROPS for w in fixed)
    cues = [w for w in fixed if w in VOTE and (w not in NEEDS_OBJECT or objects or it_drops and w in DROPS) or w in GENERIC]
    about_me = bool(SELF_DESCRIPTION.match(" ".join(words)))  # "i'm a tourist": says who asks, not where
    for k, w in enumerate(words):
        if about_me:
            break
        if w in filler or (k and words[k - 1] in DESCRIBERS):  # "meeting a friend": a describer, no name
            continue
        if w not in VOTE and w not in GENERIC and correct(w) == w and len(w) >= 5 and w in landmark_words:
            return "unread", None, f"'{w}' looks like a place name"
    if not cues and LENGTH_OK.search(" ".join(fixed)):  # "don't care if it's longer": the shortest route is not asked for
        return "negated", "shortest", "length said not to matter"
    short = bool(SHORT_PHRASES.search(" ".join(fixed)))
    if not cues and not short and any(w in ACTIVITY for w in fixed) and (
            CONTINUITY.search(" ".join(fixed)) or CONTINUITY.search(" ".join(words))):
        if asked & {"inverse-signal", "widest"}:  # "the best connection? I'll be on a call the whole walk": why, not what
            return "filler", None, "the reason for the signal objective asked"
        return "objective", "coverage", "read as coverage from its words (connected all the way)"  # "stream video the whole way"
    if not cues and not short and any(w in WAYS for w in core) and any(w not in WAYS for w in core):  # "the busy streets"
        return "unread", None, "it describes the streets in a way CTMap does not plan for"
    if not cues and not short:
        if any(w in MULTIPLIERS for w in fixed) and any(w in LENGTH_WORDS for w in fixed):  # "more than twice as long"
            return "unread", None, "it looks like a detour limit; say it as e.g. 'at most 20% longer' or 'no more than twice as long'"
        if any(w in OPTIMISE for w in fixed):
            return "unread", None, "it asks to optimise something CTMap does not know"
        if after_place and words[0] not in CONNECTORS:
            return "unread", None, "it may be part of a place's name"
        if MAKE_IT.search(joined):  # "make it pretty": asks for the route to be something, in words CTMap does not know
            return "unread", None, "it asks for the route to be something CTMap does not plan for"
        if any(w in NEGATORS for w in words) and any(w not in NEGATED_HARMLESS | DEVICES | NEGATORS for w in core):
            return "unread", None, "it says what to leave out in words CTMap does not know"  # "no ded zones"
        return "filler", None, ""
    votes = {VOTE[w] for w in cues if w in VOTE} | ({"shortest"} if short else set())
    continuity = bool(CONTINUITY.search(" ".join(fixed)) or CONTINUITY.search(" ".join(words)))
    if continuity:
        votes.add("coverage")
    if not votes and any(w in GENERIC for w in cues) and any(w in IMPORTANCE for w in fixed):
        votes.add("inverse-signal")
    if votes == {"shortest"} and any(w in GENERIC for w in cues) and not any(w in NEGATORS for w in fixed):
        votes.add("inverse-signal")  # "quick but with decent signal", "distance and coverage": two asks, not the shortest alone
    if "balanced" in votes:  # "a mix of short and well covered": the balance of what it mixes
        votes = {"balanced"}
    elif votes == {"inverse-signal", "coverage"} and continuity:
        votes = {"coverage"}  # "solid bars the whole walk": signal without a break is the coverage objective
    # a negator negates the cues of its own part of the clause ("in a hurry so don't go crazy with it": not the hurry)
    parts, cur = [], []
    for w in fixed:
        if w in CLAUSE_SPLIT:
            parts.append(cur)
            cur = []
        else:
            cur.append(w)
    parts.append(cur)
    negated = any(any(w in NEGATORS for w in p) and any(w in cues or w in VOTE for w in p) for p in parts)
    cued = [p for p in parts if any(w in cues or w in VOTE for w in p)]
    if negated and len(cued) >= 2 and len(parts) <= 4:
        # "not in a hurry but signal matters": each part read on its own; one asked and the others given up
        reads = [read_clause(p, filler, landmark_words, asked=asked) for p in cued]
        pos = {o for k, o, _ in reads if k == "objective"}
        neg = {o for k, o, _ in reads if k == "negated"}
        if all(k in ("objective", "negated") for k, _, _ in reads) and len(pos) == 1 and not pos & neg:
            best = next(iter(pos))
            return "objective", best, f"read as {best}, its parts apart ({', '.join(sorted(neg))} given up)"
    if len(votes) == 2 and "shortest" in votes and votes <= {"shortest"} | SIGNAL_PAIR and not negated and HEDGE.search(" ".join(fixed)):
        return "objective", "balanced", "read as a balance: a moderated ask beside a second one"
    if not votes and not negated and asked and (set(asked) <= SIGNAL_OBJECTIVES or "coverage" in asked) and all(w in GENERIC for w in cues) \
            and not any(w in OPTIMISE for w in fixed):  # "minimum signal" restates nothing ("the signal has been terrible" does)
        return "filler", None, "restates the signal objective"
    sims = similarities(" ".join(fixed))
    sure = None
    if sims is not None:
        ranked = sorted(sims.items(), key=lambda kv: -kv[1])
        (top, s1), (second, s2) = ranked[0], ranked[1]
        need = MARGIN_SIGNAL if {top, second} == SIGNAL_PAIR else MARGIN
        if s1 >= THRESHOLD and s1 - s2 >= need:
            sure = top
    if len(votes) == 1:
        best = next(iter(votes))
        # an explicit "all the way" decides between the two signal objectives, which the model confuses
        if sure is not None and sure != best and not (continuity and {sure, best} == SIGNAL_PAIR):
            return "unread", None, f"its words and its meaning disagree ({best} vs {sure})"
        how = f"read as {best} from its words" + (f", and by meaning (similarity {s1:.2f})" if sure else "")
    elif not votes and negated and any(w in INDIFFERENT for w in fixed):  # "I'm not fussed about signal": signal given up
        return "negated", "inverse-signal", "the signal said not to matter"
    elif not votes and not negated and any(w in WEAKNESS for w in fixed):  # "the reception might get patchy": a remark
        return "unread", None, "it says the signal may be weak but not what the route should do about it"
    elif sure == "widest" and not votes:  # "the signal may get weak": the weakest point is asked for in words of its own
        return "unread", None, f"not sure what it asks for (nearest: widest, similarity {s1:.2f}, with no word for the weakest point)"
    elif sure == "balanced" and len(votes) == 2 and "shortest" in votes and votes <= {"shortest"} | SIGNAL_PAIR and not negated:
        best = sure  # "mostly distance but reception counts too": two asks the model reads as their trade-off
        how = f"read as balanced: length and signal asked together, a trade-off by meaning (similarity {s1:.2f})"
    elif sure is not None and (not votes or sure in votes and votes <= SIGNAL_PAIR):  # two asks are never picked between
        best = sure
        how = f"read as {best} by meaning (similarity {s1:.2f})"
    elif sims is not None:
        return "unread", None, f"not sure what it asks for (nearest: {top}, similarity {s1:.2f})"
    else:
        return "unread", None, "no single objective in its words" if not votes else "several objectives in its words"
    if negated and best != "coverage":
        return "negated", best, how
    return "objective", best, how
