"""Endpoint roles said in free sentences, rewritten to the reader's role words before its passes.

The offline reader (:mod:`.parser`) assigns places to the start and the destination by role words
("from", "to", "via", "avoid"). People also say where they are and where they go in other ways; this
module rewrites those cues, in general forms, to the role words:

- **destination**: "X is where I'm headed / going", "X is my destination", "my friends are at X",
  "landing at X", "(and then) before finishing / ending at X", "want to see / visit X";
- **start**: "X is where I am / I'm starting", "I'm outside / in front of X", "launch point X";
- **field words**: "my start is X", "destination is X" read as "start X", "destination X";
- **arrows**: "A ➡️ B", "A → B", "A -> B" read as "A to B"; two or more arrows are a chain
  ("A -> B -> C": B is a via point, :func:`arrows`); a single spaced dash between two names
  ("Makkaratalo – Milliklubi") is "to" only when the query has no other role word;
- **asides** that ask nothing of the route ("sorry to bother you", "battery at 4%", "a short break
  between lectures", "no idea where anything is") are dropped.

Nothing here decides a place: a rewritten cue still needs a known place or point after it, and an
unread word still refuses (:mod:`.meaning`).
"""

from __future__ import annotations

import re

#: arrows between two places ("A ➡️ B", "A → B", "A -> B", "A => B")
ARROW = re.compile(r"\s*(?:-+>|=>|[\u2192\u2794\u279c\u279d\u279e\u27a1\u27f6\u21d2\u2799\u27a4]\ufe0f?)\s*")
#: one spaced dash between two words ("Makkaratalo – Milliklubi"), not a minus ("- 90")
DASH = re.compile(r"(?<=[^\W\d_]|[.')])\s+[\u2013\u2014-]\s+(?=[^\W\d_]|\()")
_ROLE_WORD = re.compile(r"\b(?:from|to|towards?|via|between|start(?:ing)?|destination|origin|heading|headed)\b", re.I)

_I = r"(?:i|we)(?:'m|'re|\s+am|\s+are)?"
_PEOPLE = (r"(?:friends?|mates?|colleagues?|coworkers?|co-workers?|family|parents?|kids?|wife|husband|partner|"
           r"girlfriend|boyfriend|team|group|class|classmates?|mum|mom|dad|brother|sister|date|boss|client|"
           r"guests?|others|people|buddy|buddies|pals?)")
_CLAUSE_START = r"(^|[,.;:!?|]\s*|\band\s+)"

REWRITES = [
    # "from start to finish": all the way (no start, no destination)
    (re.compile(r"\bfrom\s+(?:the\s+)?(?:start|beginning)\s+(?:to|till|until)\s+(?:the\s+)?(?:finish|end)\b"), " all the way "),
    # "X is where I'm headed", "X is my destination": X is the destination
    (re.compile(_CLAUSE_START + r"([^,.;:!?|]+?)\s+(?:is|(?:-\s+)?(?:that's|thats|that is|which is))\s+(?:where\s+" + _I + r"\s+(?:headed|heading|going|off to|walking)"
                r"(?:\s+to)?|where\s+(?:i|we)\s+(?:need|have|want|ought|must|should|am supposed|are supposed)\s+(?:to\s+)?"
                r"(?:be|go|get)(?:\s+to)?|(?:my|our|the)\s+(?:destination|goal|target|end point|endpoint))\b"), r"\1 to \2 "),
    # "X is where I am", "X is my starting point": X is the start
    (re.compile(_CLAUSE_START + r"([^,.;:!?|]+?)\s+is\s+(?:where\s+" + _I + r"\s+(?:now|currently|standing|starting|"
                r"start(?:ing)? from)|where\s+(?:i|we)\s+(?:start|begin|set off|set out)|where\s+" + _I + r"(?:\s+right\s+now)?(?=\s*(?:[,.;:!?|]|$|and\b))|(?:my|our|the)\s+(?:start(?:ing)? point|start|origin|location))\b"), r"\1 from \2 "),
    # "my hotel is Hotel Kämp", "our meeting is at Kappeli": where I go
    (re.compile(r"\b(?:my|our)\s+(?:hotel|hostel|office|home|flat|apartment|meeting|appointment|class|lecture|dinner|lunch|"
                r"date|gym|workplace|work|school|train|bus|ride)\s+(?:is|will be)\s+(?!(?:about|going|leaving|late|delayed|cancell?ed|due|soon|"
                r"early|full|closed|open|over|done|starting|not|in\s+\d|at\s+\d|waiting|ready|booked|leaving)\b)(?:at\s+|in\s+)?"), " to "),
    # "my phone shows X", "GPS says X": where I am
    (re.compile(r"\b(?:my\s+|the\s+)?(?:phone|gps|location|position|app|device|map)\s+(?:shows|says|reads|gives|puts me at|"
                r"has me at|is)\b(?:\s+(?:me\s+)?(?:at|as)\b)?(?=\s*(?:<p\d+>|\d+\.\d+\s*,?\s*\d+\.\d+))"), " from "),
    # "I have a meeting at X", "we've got a table at X": where it is is where I go
    (re.compile(r"\b(?:i|we)\s*(?:have|'ve got|have got|got)\s+(?:a|an|my|our)\s+(?:meeting|appointment|class|lecture|date|dinner|lunch|"
                r"interview|reservation|booking|table|show|concert|gig|shift)\s+(?:at|in)\b"), " to "),
    # "my friends are at X", "the team is waiting at X": where they are is where I go
    (re.compile(r"\b(?:my|our|the)\s+" + _PEOPLE + r"\s+(?:is|are|will be|'s|'re)\s+(?:already\s+|waiting\s+|"
                r"sitting\s+|staying\s+)?(?:at|in)\b"), " to "),
    # "I'm outside X", "standing in front of X": X is the start
    (re.compile(r"\b(?:" + _I + r"\s+(?:stood\s+|standing\s+|sat\s+|sitting\s+|waiting\s+)?|standing\s+|waiting\s+)(?:right\s+)?"
                r"(?:outside|in front of|next to|near|close to)\b(?=\s+(?:the\s+)?[a-z<])"), " from "),
    (re.compile(r"\b" + _I + r"\s+(?:stood|sat|parked)\s+(?:at|in)\b"), " from "),
    (re.compile(r"(?:^|(?<=[,.;:!?|]\s))(?:me|us)\s+(?:at|in)\b"), " from "),  # "me at Ateneum, want to Stockmann"
    (re.compile(r"\b(?:i'm|i am|we're|we are)\s+(?:currently\s+|now\s+)?(?:sitting|standing|waiting|stuck|having\s+(?:a\s+)?(?:coffee|lunch|dinner|"
                r"breakfast|drink|beer))\s+(?:in|at|inside)\b(?=\s+(?:the\s+)?[a-z<])"), " from "),
    (re.compile(r"\b" + _I + r"\s+(?:over|here|now|already|still|just)\s+(?:at|by)\b"), " from "),
    # "going to meet friends at X": where they are is where I go
    (re.compile(r"\b(?:(?:going|off|want|need|have|heading)\s+to\s+)?meet(?:ing)?\s+(?:up\s+with\s+)?(?:my\s+|our\s+|some\s+|a\s+)?"
                + _PEOPLE + r"\s+(?:at|in)\b"), " to "),
    # "I'm in Sokos right now" (not "I'm in a hurry", "in no rush", "in the middle of a call")
    (re.compile(r"\b(?:i'm|i am|we're|we are)\s+(?:currently\s+|now\s+)?in\s+(?!(?:a|an|no|my|our|your|front|the middle|the mood|"
                r"trouble|love|pain|town|luck|time|charge|need|hurry|rush|helsinki|a rush|the city|the area)\b)(?=[a-z<])"), " from "),
    (re.compile(r"\b(?:currently\s+|now\s+)?(?:standing|waiting|sitting|stood|sat)\s+(?:right\s+)?by\b(?=\s+(?:the\s+)?[a-z<])"), " from "),
    # "... and Porthania my starting point": the "is" left out after "and"
    (re.compile(r"(\band|,)\s+([^,.;:!?|]+?)\s+(?:my|our)\s+(?:start(?:ing)? point|start|origin)\b"), r" \1 from \2 "),
    (re.compile(r"(\band|,)\s+([^,.;:!?|]+?)\s+(?:my|our)\s+(?:destination|goal|end point|endpoint)\b"), r" \1 to \2 "),
    # "launch point X", "take off from X", "landing at X"
    (re.compile(r"\b(?:launch(?:ing)?\s+(?:point|site|spot|pad|from|at)|take[- ]?off\s+(?:from|at|point)|taking off from)\b"), " from "),
    (re.compile(r"\blanding\s+(?:(?:point|site|spot|zone|pad)\s+)?(?:at|in|on)?\b|\b(?:land|touch(?:ing)? down)\s+(?:at|in|on)\b"),
     " to "),
    # "leaving X for Y", "setting off from X for Y": Y is the destination
    (re.compile(r"\b(?:leaving|leave|departing|depart|setting off from|set off from|heading out of|head out of|setting out from)\s+"
                r"([^,.;:!?|]+?)\s+for\s+(?!(?:a|an|the|my|our)\s+(?:walk|stroll|while|bit|minute|moment|change)\b|good\b|now\b)"), r" from \1 to "),
    # "walking home to X", "going back home to X": X is the destination (and home)
    (re.compile(r"\b(?:walk|walking|head|heading|go|going|get|getting|come|coming)\s+(?:back\s+)?home\s+to\b"), " to "),
    # "coming from X", "setting off from X": the start
    (re.compile(r"\b(?:coming|walking|starting out|setting off|setting out|heading out|leaving)\s+from\b"), " from "),
    # "visit X, then Y, end at Z": the places visited before a destination named after them are via points
    (re.compile(r"\b(?:visit|visiting|see|seeing|drop by|dropping by)\b(?=[^.;!?|]*?\b(?:end(?:ing)?\s+(?:up\s+)?at|finish(?:ing)?\s+at|"
                r"destination|and then (?:to|on to)|before (?:going|heading|walking) (?:on\s+)?to)\b)"), " via "),
    # "(and then) before finishing at X", "ending up at X"
    (re.compile(r"\b(?:and\s+)?(?:then\s+)?(?:before\s+)?(?:finishing|finish|ending up|end up|winding up|wrapping up)"
                r"\s+(?:at|in)\b"), " to "),
    # "where I'm going: X. Where I am: Y": field words
    (re.compile(r"\bwhere\s+" + _I + r"\s+(?:going|headed|heading|walking)(?:\s+to)?\s*(?=[:=])"), " destination "),
    (re.compile(r"\bwhere\s+" + _I + r"(?:\s+(?:now|currently|right now|starting(?:\s+from)?))?\s*(?=[:=])"), " start "),
    # "from here (Forum)": the place in brackets is where "here" is
    (re.compile(r"\b(?:here|there)\s*\(\s*([^()<>]+?)\s*\)"), r" \1 "),
    # "Forum start, Kappeli end": a role word closing a clause after its place
    (re.compile(_CLAUSE_START + r"(?!(?:the|a|an|my|our|at|in|to|and|then|from)\b)([^,.;:!?|]+?)(?<!\bat the)(?<!\bin the)\s+(?:start(?:ing)? point|start|origin)"
                r"(?=\s*(?:[,.;:!?|]|$))"), r"\1 from \2 "),
    (re.compile(_CLAUSE_START + r"(?!(?:the|a|an|my|our|at|in|to|and|then|from)\b)([^,.;:!?|]+?)(?<!\bat the)(?<!\bin the)\s+(?:end(?:ing)? point|end|destination|finish)"
                r"(?=\s*(?:[,.;:!?|]|$))"), r"\1 to \2 "),
    # "goal (x, y)", "goal: (x, y)": a point after "goal" is the destination ("goal: shortest" names the objective)
    (re.compile(r"\b(?:my\s+|our\s+|the\s+)?goal\s*(?:[:=]|is|is at)?\s*(?=<p\d+>)"), " destination "),
    # "via the shortest route", "through the quickest path": how, not a via point
    (re.compile(r"\b(?:via|through)\s+(?=(?:the|a)\s+(?:shortest|quickest|fastest|most direct|strongest|best|most covered|"
                r"best[- ]covered|best[- ]connected)\b)"), " with "),
    # "grab a coffee at X first", "pick up a parcel at X on the way": an errand on the way is a via point
    (re.compile(r"\b(?:grab|grabbing|get|getting|pick up|picking up|buy|buying|collect|collecting|fetch|fetching|drop off|dropping off|"
                r"post|posting|print|printing|withdraw|withdrawing|return|returning)\s+(?!me\b|us\b|there\b|to\b|from\b)(?:[a-z']+\s+){0,3}?at\s+"
                r"(?=[^,.;!?|]*?\b(?:first|on the way|along the way|en route|on my way)\b)"), " via "),
    # "tethered to my phone", "connected to my laptop": a device, not a destination
    (re.compile(r"\bto\s+(?=(?:my|our|his|her|their|the)\s+(?:phone|phones|mobile|smartphone|laptop|tablet|headset|glasses|"
                r"watch|hotspot|device|router|car|bike)\b)"), " with "),
    # "my start is X", "the destination is X", "target: X"
    (re.compile(r"\b(?:my\s+|our\s+|the\s+)?(start(?:ing)? point|start|origin|destination|target|end point|endpoint)"
                r"\s+(?:is|=|will be)\b"), r" \1 "),
    (re.compile(r"\btarget\b"), " destination "),
    # "the quickest way to get from X to Y": "to get" is no destination
    (re.compile(r"\bto\s+(?:get|go|walk|travel|head|make it|find my way)\s+(?=from\b)"), " "),
    # "I want to see Ateneum", "we'd like to visit Kappeli": the destination
    (re.compile(r"\b(?:want|wants|like|need|needs|hope|hoping|plan|planning|wish|going)\s+to\s+(?:go\s+and\s+)?"
                r"(?:see|visit|check out)\b(?!\s+(?:the\s+|a\s+)?(?:route|path|way|map|options?|how|which|what|if|whether)\b)"),
     " to "),
    # "... and going to Kinopalatsi", "I'm walking to X": motion to a place (not "going to need", "going to keep")
    (re.compile(r"(\band|\bi'm|\bwe're|\bam|\bare|\bnow|^|[.;:!?|,])\s*(?:going|heading|walking|off)\s+to\b(?!\s+(?:need|be|have|want|walk|take|keep|stay|"
                r"get|make|try|use|go|do|see|visit|lose|drop|run|miss|arrive|head|start|stream|call|check|meet|find|plan|ask)\b)"), r"\1 to "),
    # "pop over to X", "nip to X": a verb of going, then the destination
    (re.compile(r"\b(?:pop|popping|nip|nipping|hop|hopping|dash|dashing|zip|zipping)\s+(?:over\s+|across\s+|down\s+)?to\b"), " to "),
    # "run it through Algorithm 1": the method, not a via point
    (re.compile(r"\b(?:run|put|feed|pass|push)\s+(?:it|this|that|the route)\s+through\b"), " using "),
    # "go around X rather than across it": the avoid says it all
    (re.compile(r"\b(?:rather than|instead of)\s+(?:going\s+|walking\s+|cutting\s+)?(?:across|through|over|into)\s+it\b"), " "),
    # "I care most about the weakest signal ...", "what I care about most is a strong signal": the words after say the
    # objective; the preamble only says it is the one that counts (so only before a word about signal or length)
    (re.compile(r"\b(?:(?:what\s+)?(?:i|we)\s+care\s+(?:about\s+)?(?:most|the most|mostly|above all)(?:\s+about)?(?:\s+is)?)\b"
                r"(?=[^,.;:!?|]{0,40}?\b(?:signal|reception|coverage|connection|connectivity|bars|distance|length|shortest|short)\b)"), " "),
    # "minus 95 dBm": a negative number
    (re.compile(r"\bminus\s+(?=\d)"), "-"),
]
#: asides about the asker or the asking ("can you real quick find me ...", "sorry to bother you"): dropped
ASIDES = re.compile(
    r"\b(?:(?:real|really|super)\s+quick(?:ly)?(?=\s+(?:find|show|give|get|plan|tell|route|help|check|make|"
    r"figure|work|look|compute|calculate|suggest))|quick (?:question|one|q)\b"
    r"|sorry\s+to\s+(?:bother|trouble|disturb|interrupt|ask|pester)\s+you"
    # "if it's not too much trouble", "if you don't mind": politeness, asking nothing of the route
    r"|if\s+(?:it'?s|it\s+is|that'?s|that\s+is)\s+(?:not\s+(?:too\s+much\s+(?:trouble|bother|hassle|to\s+ask)|a\s+(?:problem|bother|hassle))|no\s+(?:trouble|problem|bother|hassle))"
    # "how long to walk to X", "how far is it": the answer says how long; the words ask nothing more of the route
    r"|how\s+(?:long|far)(?:\s+(?:is\s+it|does\s+it\s+take|will\s+it\s+take|would\s+it\s+take|would\s+it\s+be|it\s+takes|it\s+is))?(?=\s+to\s+(?:walk|get|go)\b|\s*[?,.]|\s+(?:from|to)\b)"
    r"|if\s+you\s+(?:don'?t|do\s+not)\s+mind|if\s+you\s+(?:would|could|can)\s+be\s+so\s+kind"
    r"|for\s+the\s+(?:navigation\s+|route\s+|routing\s+|map\s+)?(?:bot|assistant|app)"
    r"|(?:visiting\s+)?from\s+(?:abroad|overseas|out of town|far away|elsewhere|another (?:city|country))"
    r"|good\s+(?:morning|afternoon|evening|day|night)|have\s+a\s+(?:good|nice|great)\s+(?:day|one|evening)"
    r"|(?:(?:i'm\s+|i\s+am\s+)?(?:a|an|just\s+a)\s+)?(?:tourist|visitor|stranger|newcomer)\s+here(?:\s+with)?"
    r"|(?:with\s+)?no\s+idea\s+where\s+(?:anything|everything|things|stuff|i\s+am|i'm)(?:\s+is)?"
    r"|first\s+time\s+(?:in|visiting)\s+(?:town|the\s+city|this\s+city)|new\s+(?:here|in\s+town|to\s+(?:the|this)\s+city)"
    # "with a cheap phone", "on my old mobile": the device described, nothing asked of the route
    r"|(?:(?:with|on|using)\s+)?(?:a|an|my|our)\s+(?:(?:cheap|cheapo|old|older|basic|budget|ancient|low[- ]end|prepaid|foreign|dual[- ]sim|"
    r"second[- ]hand|tiny|small)\s+){1,2}(?:phone|mobile|smartphone|handset|cellphone|cell phone)\b"
    # "phone almost dead", "my battery is nearly flat": the device's battery, not the signal (a signal word never matches)
    r"|(?:my\s+)?(?:phone|mobile|battery|phone'?s?\s+battery)(?:'s|\s+is)?\s+(?:almost|nearly|about|practically|basically|close to|all but)?\s*(?:dead|dying|flat|empty)\b"
    r"|(?:my\s+)?(?:phone'?s?\s+)?battery(?:'s|\s+is)?\s+(?:at|on|down to)\s+\d{1,2}\s*(?:%|percent\b)"
    r"|(?:my\s+)?(?:phone|battery)(?:'s|\s+is)?\s+(?:at|on|down to)\s+\d{1,2}\s*(?:%|percent\b)(?:\s+(?:battery|charge))?"
    # "searching for signal drains it even faster": why the battery matters (the objective is asked elsewhere, or the default)
    r"|(?:searching|looking|hunting|scanning)\s+for\s+(?:a\s+)?(?:signal|reception|network|coverage|service)\s+(?:drains|kills|eats|burns|empties|uses up)"
    r"(?:\s+(?:through|up))?\s+(?:it|the\s+battery|my\s+battery|the\s+phone|my\s+phone)(?:\s+(?:even\s+|much\s+|way\s+)?(?:faster|quicker|more|quickly|fast))?"
    r"|(?:(?:a|my|our)\s+)?(?:short\s+|quick\s+|little\s+|long\s+)?break\s+between\s+(?:lectures|classes|meetings|shifts|"
    r"sessions|talks|lessons|exams|trains|flights)"
    r"|between\s+(?:lectures|classes|meetings|shifts|sessions|lessons|exams)"
    # "a group of 5", "the four of us", "3 friends": how many ask, not a quantity of the route
    r"|(?:a\s+|our\s+|the\s+)?(?:group|party|team|family|bunch|class)\s+of\s+\d{1,3}(?:\s+(?:people|persons|friends|students|kids|adults|tourists))?"
    r"|(?:the\s+|all\s+)?\d{1,2}\s+of\s+us|(?<![\d.,\-])\d{1,2}\s+(?:people|persons|friends|students|kids|children|adults|tourists|colleagues)\b)")


#: an arrow pointing back ("Kappeli <- Sokos", "Kappeli ← Sokos"): the place after it is the start
BACK_ARROW = re.compile(r"\s*(?:<-+(?!\s*\d)|<=(?!\s*[-+]?\d)|\u2190\ufe0f?|\u2b05\ufe0f?)\s*")


def arrows(text: str) -> tuple[str, bool]:
    """Arrows (and a lone spaced dash) as "to", on the raw text; True when they chain 3+ places. One arrow
    pointing back, and none forward, reads as "from" ("Kappeli <- Sokos": Kappeli from Sokos)."""
    if len(BACK_ARROW.findall(text)) == 1 and not ARROW.search(text):
        text = BACK_ARROW.sub(" from ", text)
    n = len(ARROW.findall(text))
    if n:
        text = ARROW.sub(" to ", text)
    elif len(DASH.findall(text)) == 1 and not _ROLE_WORD.search(text):
        text = DASH.sub(" to ", text)
    return text, n >= 2


def joined_names(t: str, tokens, is_name) -> str:
    """"Kappeli-Forum": one word of two known names joined by a hyphen (the word itself in no name) read as
    "Kappeli to Forum", only where the query has no role word and no other such pair (normalised text)."""
    pairs = [m for m in re.finditer(r"(?<![\w-])([a-z]{3,})-([a-z]{3,})(?![\w-])", t)
             if m.group(0) not in tokens and is_name(m.group(1)) and is_name(m.group(2))]
    if len(pairs) != 1 or _ROLE_WORD.search(t):
        return t
    m = pairs[0]
    return f"{t[:m.start()]}{m.group(1)} to {m.group(2)}{t[m.end():]}"


#: what may stand between two places read in the order written ("Forum Kappeli", "Forum, then Kappeli")
IN_ORDER = ([], [","], ["then"], [",", "then"], ["and", "then"], ["next"], [",", "next"], ["and", "next"])


def positional(tokens: list[str], place) -> tuple[list[str], tuple[str, str] | None]:
    """Two places and no role word at all ("Stockmann Ateneum fastest", "Shortest path Forum Kappeli", "Forum,
    then Kappeli"): the first written is the start, the second the destination, as a route planner's two fields
    read; three or more with "then" between each two ("A, then B, then C") are a chain, the places between
    via points. Only when the query holds exactly two places (or such a chain), each named exactly
    (``place(words)``: "place", "ambiguous" or None), nothing but :data:`IN_ORDER` between them; a third place, a name that could mean
    several places, or a role word anywhere leave ``tokens`` as they are (the reader then refuses or reads
    the role words), and so do the places alone, with no other word ("Forum Kappeli": the query must ask
    for a route, an objective or anything the reader then reads; "then" is such a word). Returns the tokens with "from" and "to" put in, and the two spans' words (or None)."""
    spans, i = [], 0
    while i < len(tokens):
        for n in range(min(6, len(tokens) - i), 0, -1):
            words = tokens[i:i + n]
            if not all(re.fullmatch(r"<p\d+>|[a-z0-9][a-z0-9'\-]*", w) for w in words):
                continue
            got = place(words)
            if got == "ambiguous":
                return tokens, None
            if got:
                spans.append((i, i + n))
                i += n
                break
        else:
            i += 1
    seps = [tokens[a[1]:b[0]] for a, b in zip(spans, spans[1:])]
    inside = {k for a, b in spans for k in range(a, b)}
    if not any(re.fullmatch(r"[a-z][a-z'\-]*|\|", w) for k, w in enumerate(tokens) if k not in inside):  # "|": a phrase read
        return tokens, None  # "(40, 60) (62, 41)", "Forum Kappeli": the places alone ask for nothing ("Forum, then Kappeli" does)
    if len(spans) < 2 or any(sep not in IN_ORDER for sep in seps) or len(spans) > 2 and any(
            not {"then", "next"} & set(sep) for sep in seps):  # "A, then B, then C": a chain says its order each time
        return tokens, None
    (a0, a1), (b0, b1) = spans[0], spans[-1]
    mid = [w for k, (c0, c1) in enumerate(spans[1:-1]) for w in (["and"] if k else []) + tokens[c0:c1]]
    return (tokens[:a0] + ["from"] + tokens[a0:a1] + (["via"] + mid if mid else []) + ["to"] + tokens[b0:],
            (" ".join(tokens[a0:a1]), " ".join(tokens[b0:b1])))


def role_cues(t: str) -> str:
    """Role cues of free sentences rewritten to role words, and asides dropped (on the normalised text)."""
    t = ASIDES.sub(" ", t)
    for pat, rep in REWRITES:
        t = pat.sub(rep, t)
    return re.sub(r"\s+", " ", t).strip()
