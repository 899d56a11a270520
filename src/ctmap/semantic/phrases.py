"""The phrase tables of the offline reader (:mod:`.parser`): what each pass of it recognises.

Regular expressions and word lists, in the reader's pass order: points (latitude/longitude and
metre forms), constraints (signal floors in dBm, detour limits in percent or as a factor of the
shortest route), objectives (and the phrases that negate one), endpoint role keywords, and the
filler words a query may contain without saying anything. The texts they run on are normalised
first (:func:`ctmap.semantic.landmarks.normalize`): lower case, no accents, unified dashes.
"""

from __future__ import annotations

import re

NUM = r"[-+]?\d+(?:\.\d+)?"
_UNIT_M = r"(?:\s*(?:m|meters?|metres?)\b)?"
_DBM = r"\s*(?:dbm|db)\b"
_PCT = rf"({NUM})\s*(?:%|percent\b|per cent\b|pct\b)"
_SHORTEST_REF = r"(?:\s*(?:than|of|compared to|over)\s*(?:the\s*)?(?:shortest|direct|most direct|straight)(?:\s*(?:route|path|one|way|distance|length|option))?)"
_LONGER = rf"(?:\s*(?:longer|more distance|more walking|extra(?:\s*(?:distance|length|walking))?|detour|additional distance){_SHORTEST_REF}?)"
_QUANT = r"(?:no more than|not more than|at most|up to|max(?:imum)?|less than|under|no longer than|not longer than|only)"
#: a limit said as what not to exceed: "don't make it more than", "won't walk over" (then a factor)
_QUANT_NEG = (r"(?:(?:won'?t|will not|wouldn'?t|don'?t|do not|can'?t|cannot|shouldn'?t|should not|mustn'?t|must not|not|never)\s+(?:want\s+(?:it\s+)?to\s+)?(?:make\s+(?:it|the\s+(?:route|walk|path|trip))(?:\s+be)?\s+|"
              r"let\s+(?:it|the\s+(?:route|walk|path|trip))\s+be\s+|be\s+|go\s+|walk\s+|get\s+)?(?:more than|over|beyond|longer than))")

# ---------------------------------------------------------------- pass 1: points
GEO_PATTERNS = [
    # lat 60.17, lon 24.94   /  latitude 60.17 longitude 24.94  /  lat=60.17 lng=24.94
    (re.compile(rf"\blat(?:itude)?\s*[=:]?\s*({NUM})\s*°?\s*[,;/]?\s*(?:and\s+)?(?:lon(?:gitude)?|lng|long)\s*[=:]?\s*({NUM})\s*°?"), "latlon"),
    (re.compile(rf"\b(?:lon(?:gitude)?|lng|long)\s*[=:]?\s*({NUM})\s*°?\s*[,;/]?\s*(?:and\s+)?lat(?:itude)?\s*[=:]?\s*({NUM})\s*°?"), "lonlat"),
    # 60.17°N 24.94°E (hemisphere letters), optionally in parentheses
    (re.compile(rf"\(?\s*({NUM})\s*°?\s*([ns])\b\s*[,;]?\s*({NUM})\s*°?\s*([ew])\b\s*\)?"), "hemi_ne"),
    (re.compile(rf"\(?\s*({NUM})\s*°?\s*([ew])\b\s*[,;]?\s*({NUM})\s*°?\s*([ns])\b\s*\)?"), "hemi_en"),
    # N60.17 E24.94 (hemisphere letters first)
    (re.compile(rf"\b([ns])\s*(\d+(?:\.\d+)?)\s*°?\s*[,;]?\s*([ew])\s*(\d+(?:\.\d+)?)\s*°?(?![\w.])"), "pre_ne"),
    (re.compile(rf"\b([ew])\s*(\d+(?:\.\d+)?)\s*°?\s*[,;]?\s*([ns])\s*(\d+(?:\.\d+)?)\s*°?(?![\w.])"), "pre_en"),
    # 60.17°, 24.94° (degree signs say it is not metres; the order is read from the map)
    (re.compile(rf"\(?\s*({NUM})\s*°\s*[,;]?\s*({NUM})\s*°\s*\)?"), "degrees"),
    # gps / lat,lon / lat/lon (60.17, 24.94)
    (re.compile(rf"\b(?:gps|wgs ?84|lat\s*[/,]\s*lon(?:g)?|latlon|lat-lon)\s*(?:coordinates?|position|location|fix|reading|point)?\s*[=:]?\s*[\(\[]?\s*({NUM})\s*°?\s*[,;/\s]\s*({NUM})\s*°?\s*[\)\]]?"), "latlon"),
    (re.compile(rf"\b(?:lon(?:g)?\s*[/,]\s*lat|lonlat|lon-lat)\s*(?:coordinates?)?\s*[=:]?\s*[\(\[]?\s*({NUM})\s*°?\s*[,;\s]\s*({NUM})\s*°?\s*[\)\]]?"), "lonlat"),
]
#: degrees, minutes (and seconds) with a hemisphere: 60°10'12"N (read as decimal degrees before the patterns above)
DMS = re.compile(r"(?<![\d.])(\d{1,3})\s*°\s*(\d{1,2}(?:\.\d+)?)\s*['\u2032]\s*(?:(\d{1,2}(?:\.\d+)?)\s*(?:''|\u2032\u2032|\u2033)?\s*)?([nsew])\b")
METRE_PATTERNS = [
    # the two numbers apart ("(100)" is no point "(10, 0)")
    re.compile(rf"[\(\[]\s*(?:x\s*[=:]\s*)?({NUM}){_UNIT_M}(?:\s*[,;]\s*|\s+)(?:y\s*[=:]\s*)?({NUM}){_UNIT_M}\s*[\)\]]"),
    re.compile(rf"\bx\s*[=:]?\s*({NUM}){_UNIT_M}\s*[,;]?\s*(?:and\s+)?y\s*[=:]?\s*({NUM}){_UNIT_M}"),
]
#: "140 m east, 220 m north" (and north first): metres from the map's origin ("... of the map origin" says so again)
_OF_ORIGIN = r"(?:\s+(?:of|from)\s+(?:the\s+)?(?:map'?s?\s+|grid'?s?\s+|local\s+)?(?:origin|south[- ]?west corner|sw corner|corner))?"
EAST_NORTH = [
    (re.compile(rf"\b(\d+(?:\.\d+)?)\s*(?:m|meters?|metres?)\s+east\s*[,;]?\s*(?:and\s+)?(\d+(?:\.\d+)?)\s*(?:m|meters?|metres?)\s+north\b{_OF_ORIGIN}"), False),
    (re.compile(rf"\b(\d+(?:\.\d+)?)\s*(?:m|meters?|metres?)\s+north\s*[,;]?\s*(?:and\s+)?(\d+(?:\.\d+)?)\s*(?:m|meters?|metres?)\s+east\b{_OF_ORIGIN}"), True),
]
#: brackets holding one number, or three or more, and nothing else ("(100)", "(1, 2, 3)"): no point
NOT_A_PAIR = re.compile(rf"[\(\[]\s*{NUM}(?:\s*[,;]\s*{NUM}){{2,}}\s*[\)\]]|(?<![\w])[\(\[]\s*{NUM}\s*(?:m|meters?|metres?)?\s*[\)\]]")
BARE_PAIR = re.compile(rf"(?<![\w.\-+<])({NUM}){_UNIT_M}\s*(?:,\s*|\s+)({NUM}){_UNIT_M}(?![\w%>])(?!\.\d)(?!\s*(?:%|percent|dbm|db\b))")

# ---------------------------------------------------------------- pass 2: constraints
#: parts of a walk ("avoid any stretch weaker than -88 dBm")
_STRETCH = r"(?:areas?|spots?|places?|parts?|stretch(?:es)?|sections?|segments?|bits?|zones?|patches|patch|legs?|points?|moments?|cells?)"
THRESHOLD_PATTERNS = [
    # "RSS < -100 dBm never allowed", "anything under -95 dBm is a no-go": a level below which the route may not go
    re.compile(rf"(?:(?:the\s+)?(?:signal|rss|rssi|reception|coverage|power|anything|nothing|levels?)\s+)?(?:under|below|weaker than|lower than|worse than)\s*({NUM}){_DBM}"
               rf"\s+(?:is\s+|are\s+)?(?:never\s+(?:allowed|ok|okay|acceptable|permitted|tolerated)|not\s+(?:allowed|ok|okay|acceptable|permitted|tolerated)|"
               rf"forbidden|unacceptable|off[- ]limits|(?:a\s+)?no[- ]go|banned|prohibited)"),
    # "minimise the distance spent below -100 dBm": the metres under a floor, minimised (the coverage objective)
    re.compile(rf"(?:minimi[sz]e|minimi[sz]ing|reduce|reducing|cut|fewest|least|less|as little|as few)\s+(?:the\s+)?(?:total\s+)?"
               rf"(?:amount\s+of\s+)?(?:metres|meters|distance|time|length|walking|stretch(?:es)?)\s+(?:as possible\s+)?(?:spent\s+|walked\s+)?"
               rf"(?:(?:where|in which|while|with)\s+(?:the\s+|my\s+)?(?:signal|rss|rssi|reception|coverage)\s+(?:is\s+|drops\s+|falls\s+|goes\s+|gets\s+|dips\s+|sits\s+)?)?"
               rf"(?:below|under|beneath|weaker than|lower than|worse than)\s*({NUM}){_DBM}"),
    re.compile(rf"(?:(?:the\s+)?(?:signal|rss|reception|coverage|power)\s+(?:must|should|has to|needs to|shall|will|to)\s+)?"
               rf"(?:(?:stay|staying|stays|keep|keeping|remain|remaining|be|is|being|with)\s+(?:the\s+|it\s+)?(?:signal\s+|rss\s+|coverage\s+|reception\s+)?)?"
               rf"(?:at or above|at or over|above|over|at least|no less than|not less than|not below|never below|never under|not under|nothing below|"
               rf"nothing under|(?:never|not)\s+(?:be|go|get|fall|drop)\s+(?:worse|weaker|lower|less)\s+than|(?:never|not)\s+(?:be|go|get|fall|drop)\s+(?:below|under)|never less than|no lower than|not lower than|never lower than|never weaker than|never worse than|"
               rf"no weaker than|not weaker than|no worse than|not worse than|better than|stronger than|higher than|greater than|>=?)\s*({NUM}){_DBM}"),
    re.compile(rf"(?:never|not|doesn'?t|does not|don'?t|do not|without|no)\s+(?:ever\s+)?(?:let\s+(?:the\s+)?signal\s+)?(?:the\s+signal\s+)?"
               rf"(?:drop|drops|dropping|fall|falls|falling|go|goes|going|get|gets|dip|dips|dipping)\s+(?:below|under|beneath)\s*({NUM}){_DBM}"),
    re.compile(rf"(?:signal|rss|reception|coverage)?\s*(?:of\s+)?({NUM}){_DBM}\s*(?:or (?:better|more|above|stronger|higher)|minimum|min\b|at (?:least|minimum)|floor)"),
    # "the route should never have signal lower than -90 dBm", "never see reception below -95 dBm"
    re.compile(rf"(?:(?:the\s+)?(?:route|walk|path)\s+)?(?:(?:should|must|shall|may|can|will)\s+)?(?:never|not|doesn'?t|does not|shouldn'?t|mustn'?t)\s+(?:ever\s+)?"
               rf"(?:have|has|see|hit|get|reach|pass through)\s+(?:a\s+|any\s+)?(?:signal|rss|rssi|reception|coverage|levels?)\s+"
               rf"(?:lower than|weaker than|worse than|less than|below|under)\s*({NUM}){_DBM}"),
    # "the stream can't take anything less than -88 dBm", "my headset won't cope with signal under -90 dBm"
    re.compile(rf"(?:can'?t|cannot|won'?t|will not|doesn'?t|does not|don'?t|do not)\s+(?:take|handle|tolerate|accept|cope with|deal with|stand|"
               rf"work with|manage with|survive|live with)\s+(?:anything|any\s+signal|a\s+signal|signal|reception|levels?)?\s*"
               rf"(?:less than|lower than|weaker than|worse than|below|under|beneath)\s*({NUM}){_DBM}"),
    re.compile(rf"(?:avoid(?:ing)?|no|without|skip(?:ping)?)\s+(?:anything|anywhere|any(?:\s+{_STRETCH})?|{_STRETCH})\s+"
               rf"(?:below|under|weaker than|lower than|worse than)\s*({NUM}){_DBM}"),
    re.compile(rf"(?:minimum|min|threshold|floor|\bt(?=\s*[=:]))\s*(?:signal|rss|power|level)?\s*(?:strength\s*|level\s*)?(?:(?:should|must|has to|needs to|shall|will|can)\s+)?"
               rf"(?:(?:be|stay|remain|is)\s+)?(?:of|at|=|:)?\s*(?:at least\s+)?({NUM}){_DBM}"),
]
#: a floor without its unit, where a signal word and a negative plausible value leave no doubt ("signal above -85")
THRESHOLD_NO_UNIT = re.compile(
    r"(?:(?:stay|staying|stays|keep|keeping|remain|remaining|with)\s+)?(?:the\s+|my\s+)?(?:signal|rss|rssi|rsrp|reception|coverage|power)"
    r"(?:\s+(?:must|should|has to|needs to|to))?(?:\s+(?:stay|staying|stays|remain|remaining|be|is|being|at))?\s+"
    r"(?:above|over|at least|no less than|not less than|not below|never below|never under|no lower than|not lower than|"
    r"no worse than|not worse than|better than|stronger than|higher than|greater than)\s*(-\d{2,3}(?:\.\d+)?)(?![\w.%])"
    r"(?!\s*(?:%|percent|m\b|meters?|metres?|km|dbw|mw|w\b))")
#: "a quarter longer", "half again as far": a fraction of the shortest route as a percentage (before the detour patterns)
FRACTION = re.compile(r"\b(?:a\s+|one\s+)?(tenth|fifth|quarter|third|half)(?:\s+again)?\b(?=\s+(?:(?:as\s+)?(?:longer|more|further|farther|extra)|(?:of\s+a\s+)?detour))")
#: "detour at most a fifth", "extra distance of up to a quarter": the fraction after its detour word
FRACTION_AFTER = re.compile(r"\b((?:detour|extra distance|extra walking|extra length)\s+(?:of\s+)?(?:at most|up to|max(?:imum)?|no more than|not more than|"
                            r"under|within|of)?\s*)(?:a|one)\s+(tenth|fifth|quarter|third|half)\b")
FRACTION_PCT = {"tenth": "10%", "fifth": "20%", "quarter": "25%", "third": f"{100 / 3!r}%", "half": "50%"}
#: "signal threshold -95", "floor: -90": a floor word before a negative level, the unit left out
THRESHOLD_WORD_NO_UNIT = re.compile(r"(?:(?:the\s+|my\s+)?(?:signal|rss|rssi|rsrp|reception|coverage|power)\s+)?(?:threshold|floor)\s*(?:of|at|=|:|is)?\s*"
                                    r"(-\d{2,3}(?:\.\d+)?)(?![\w.%])")
#: "detour limit 40%", "detour cap of 1.5x": the limit word says nothing more
DETOUR_LIMIT = re.compile(r"\b(detour|extra distance|extra length)\s+(?:limit|cap|budget|allowance|tolerance|factor|maximum|max|"
                          r"capped at|capped to|limited to|of up to)\b")
DETOUR_PATTERNS = [
    (re.compile(rf"(?:keep|keeping|limit|limiting|cap|capping|hold|holding)\s+(?:the\s+|my\s+|any\s+)?(?:detour|extra distance|extra walking|extra length)\s+"
                rf"(?:to|at|under|below|within)\s*(?:a\s+max(?:imum)?\s+of\s+)?{_PCT}"), "pct"),
    # a negated limit first: "don't make it more than 25% longer" (before "25% longer" alone)
    (re.compile(rf"(?:won'?t|will not|wouldn'?t|would not|don'?t|do not|can'?t|cannot|not|never|refuse to)\s+(?:want\s+to\s+|like\s+to\s+)?"
                rf"(?:walk|go|travel|accept|tolerate|do|add|take|make\s+(?:it|the\s+(?:route|walk|path|trip))(?:\s+be)?|let\s+(?:it|the\s+(?:route|walk|path|trip))\s+be|be)?\s*(?:more than|over|beyond)\s*{_PCT}\s*(?:more|further|farther|extra|longer)"
                rf"(?:\s+(?:walking|distance))?{_SHORTEST_REF}?"), "pct"),
    (re.compile(rf"(?:detour|route length)\s*(?:of\s*)?(?:{_QUANT}\s*)?({NUM})\s*(?:x|times)(?![\w.])(?:\s*(?:as\s+long\s+as\s+)?(?:the\s*)?"
                rf"(?:length\s*of\s*(?:the\s*)?)?(?:shortest|direct)(?:\s*(?:route|path|one|way|distance|length))?)?"), "factor"),
    (re.compile(rf"{_QUANT}?\s*({NUM})\s*(?:x|times)\s+(?:the\s+)?(?:detour|route length)(?:\s+(?:at most|max(?:imum)?|tops|limit))?(?![\w.])"), "factor"),
    (re.compile(rf"(?:{_QUANT}|{_QUANT_NEG})\s*({NUM})\s*(?:x|times)\s+(?:longer|as long|as far|the length)(?:{_SHORTEST_REF}|\s+as\s+(?:the\s+)?"
                rf"(?:shortest|direct|most direct)(?:\s*(?:route|path|one|way|distance|length|option))?)?(?![\w.])"), "factor"),
    # "no more than twice as long (as the shortest route)", "don't make it more than twice as long": the reference consumed
    (re.compile(rf"(?:{_QUANT}|{_QUANT_NEG}|within)\s*(twice|double)\s+as\s+(?:long|far)\b(?:\s+as\s+(?:the\s+)?(?:shortest|direct|most direct)"
                rf"(?:\s*(?:route|path|one|way|distance|length|option))?)?"), "twice"),
    (re.compile(rf"(?:(?:a|with)\s+)?(?:detour|extra (?:distance|length)|overhead)\s*[:=]?\s*(?:(?:allowed|permitted|accepted|acceptable|ok|okay)\s+)?(?:(?:may|can|could|should|must|will|is allowed to|might)\s+be\s+|is\s+)?(?:of\s*)?{_QUANT}?\s*{_PCT}"
                rf"(?:\s*(?:at most|max(?:imum)?|tops|or less))?"), "pct"),
    (re.compile(rf"within\s*{_PCT}{_SHORTEST_REF}"), "within"),
    (re.compile(rf"{_PCT}\s*(?:max(?:imum)?|at most)\s+(?:detour|extra distance|extra walking|longer)"), "pct"),
    (re.compile(rf"(?:(?:not|never|don'?t|do not)\s+(?:go\s+|walk\s+)?more than|{_QUANT})\s*{_PCT}\s*out of (?:the|my|our) way"), "pct"),
    (re.compile(rf"{_QUANT}\s*(?:an?\s+)?{_PCT}{_LONGER}"), "pct"),  # "no more than a 10% detour over the shortest"
    (re.compile(rf"{_PCT}{_LONGER}\s*(?:at most|max(?:imum)?|tops)"), "pct"),
    (re.compile(rf"(?:\b(?:a|an|accept(?:ing)?|allow(?:ing)?)\s+)?{_PCT}\s*(?:detour|longer|extra (?:distance|length|walking)){_SHORTEST_REF}?"), "pct"),
    (re.compile(rf"(?:{_QUANT}|within)\s*({NUM})\s*(?:x|times)\s*(?:as\s+long\s+as\s+|of\s+)?(?:the\s*)?(?:length\s*of\s*(?:the\s*)?)?"
                rf"(?:shortest|direct)(?:\s*(?:route|path|one|way|distance|length))?"), "factor"),
    (re.compile(rf"(?:{_QUANT}|within)\s*(twice|double)\s*(?:as\s+long\s+as\s+)?(?:the\s*)?(?:length\s*of\s*(?:the\s*)?)?"
                rf"(?:shortest|direct)(?:\s*(?:route|path|one|way|distance|length))?"), "twice"),
    (re.compile(rf"(?:walk|walking|go|going|live with|living with|accept|accepting|tolerate|tolerating|allow|allowing|take|do)\s+(?:up to\s+|at most\s+)?{_PCT}\s*(?:more|further|farther|extra|longer)"
                rf"(?:\s+(?:walking|distance))?{_SHORTEST_REF}?"), "pct"),
    (re.compile(rf"{_PCT}\s*(?:more|extra|longer|further|farther)(?:\s+(?:walking|distance|length|of a detour|detour))?\s+(?:is|would be|are|will be)\s+"
                rf"(?:ok|okay|fine|acceptable|alright|all right|allowed|no problem)"), "pct"),
    (re.compile(rf"(?:(?:i'm|i am|we're|we are|that's|it's)\s+)?(?:ok|okay|fine|happy|good|alright)\s+with\s+(?:up to\s+|at most\s+)?"
                rf"{_PCT}\s*(?:more|extra|further|farther|longer)(?:\s+(?:walking|distance|length|of a detour))?{_SHORTEST_REF}?"), "pct"),
    (re.compile(rf"(?:{_QUANT}|within)\s*({NUM})\s*(?:x|times)\s*(?:as\s+long\s+as\s+)?(?:the|its|my)\s+"
                rf"(?:distance|length|route length|walking distance)"), "factor"),
]

# ---------------------------------------------------------------- pass 3: objectives
_LEN = r"(?:(?:walking|travel|route|trip)\s+(?:distance|length|time)|distance|length|speed|time|walking|shortness|(?:a\s+)?short(?:er)?\s+(?:walk|route|path|distance)|short|quick|fast)"
_SIG = r"(?:(?:(?:good|strong|decent|solid|high)\s+)?(?:signal(?:\s+strength)?|coverage|connectivity|reception|connection|bars)|well[- ](?:covered|connected))"
_AND = r"(?:and|against|with|vs\.?|versus|or)"
_PAIR = rf"(?:the\s+)?(?:{_LEN}\s+{_AND}\s+(?:the\s+|an?\s+)?{_SIG}|{_SIG}\s+{_AND}\s+(?:the\s+|an?\s+)?{_LEN})"
#: the two objectives by name or as a route ("shortest and best-signal", "the strongest route and the shortest one")
_LEN2 = rf"(?:{_LEN}|shortest|quickest|fastest|most direct)(?:\s+(?:route|path|one|way|option))?"
_SIG2 = rf"(?:{_SIG}|(?:best|strongest|good)[- ]signal|strongest|best[- ]connected|best[- ]covered)(?:\s+(?:route|path|one|way|option))?"
_PAIR2 = rf"(?:the\s+)?(?:{_LEN2}\s+{_AND}\s+(?:the\s+|an?\s+)?{_SIG2}|{_SIG2}\s+{_AND}\s+(?:the\s+|an?\s+)?{_LEN2})"
NEG = r"(?:not|no|never|avoid|avoiding|without|hate|dislike|instead of|rather than|other than|except|don't|dont|isn't|doesn't)\s+(?:[\w']+\s+){0,2}"
#: the widest objective in general words: the weakest point's signal (a word for the minimum, then what it is
#: of) raised ("the worst signal is least bad", "keeps the minimum signal highest", "optimise the worst-case
#: signal"); no "and", "but" or "or" between the two halves, so two asks are not read as one
_MINW = r"(?:weakest|worst|lowest|smallest|minimum|min|poorest|bottleneck|(?<=signal )floor)(?:[- ]case)?"
_OF_SIG = r"(?:signal|rss|rssi|reception|coverage|connection|point|spot|link|level|strength|along|on|of|in|part|stretch|bar|bars|readings?|values?|bits?|sections?|segments?|moments?)"
_MAXW = (r"(?:highest|strongest|best|largest|maximal|maximum|maximi[sz]ed|least (?:bad|weak|poor|terrible)|"
         r"as (?:high|strong|good|large|decent) as (?:possible|it can be|can be|we can|you can|i can)|(?:high|strong|good)(?:\s+as\s+possible)?|"
         # "the worst spot should still have decent signal": the weakest point's signal good enough
         r"(?:still\s+)?(?:have|has|get|gets|with|keep|keeps)\s+(?:a\s+)?(?:decent|good|strong|ok|okay|usable|acceptable|solid)\s+(?:signal|reception|coverage|bars)|"
         # "the weakest point of the route should still be decent"
         r"(?:(?:should|must|has to|needs to|ought to)\s+)?(?:still\s+)?(?:be|stay|remain)\s+(?:decent|good|ok|okay|usable|acceptable|solid|reasonable|fine|strong))")
WIDEST_GENERAL = (rf"(?:the\s+|my\s+)?(?:signal|reception|coverage|connection)\s+at\s+its\s+(?:weakest|worst|lowest)\s+(?:should|must|has to|needs to|to)?\s*(?:still\s+)?(?:be|stay|remain)\s+"
                  rf"(?:as (?:good|strong|high) as (?:it gets|possible|it can be)|decent|good|ok|okay|usable|acceptable|solid|reasonable|fine|strong)|"
                  # "the worst-signal spot ...", "the weakest-signal moment of the walk: make it as good as it can be"
                  rf"(?:the\s+)?{_MINW}[\s-]+{_OF_SIG}\b(?:\s*:?\s+(?!and\b|but\b|or\b|then\b|avoid)[a-z'-]+){{0,6}}?\s*:?\s+{_MAXW}"
                  rf"|(?:maximi[sz](?:e|es|ed|ing)|optimi[sz](?:e|es|ed|ing)|rais(?:e|es|ed|ing)|boost(?:s|ed|ing)?|improv(?:e|es|ed|ing)|"
                  rf"increas(?:e|es|ed|ing)|lift(?:s|ed|ing)?)\s+(?:the\s+|my\s+|our\s+)?{_MINW}(?:\s+{_OF_SIG})?(?:\s+(?:level|strength))?")
#: the signal said never to get weak ("I don't want the signal to ever get weak", "so my signal never goes bad",
#: "without the reception ever getting poor"): signal without a weak stretch is the coverage objective; the
#: negation is part of the phrase (so it is not read as a negated objective)
_SIGW = r"(?:the\s+|my\s+|our\s+)?(?:signal|reception|coverage|connection|connectivity|network|bars|5g|4g|lte)"
_WEAK = (r"(?:get|gets|getting|go|goes|going|become|becomes|becoming|turn|turns|turning|be|is|being|fall|falls|falling|grow|grows)\s+"
         r"(?:too\s+|very\s+|really\s+|that\s+|super\s+)?(?:weak|bad|poor|low|patchy|spotty|shaky|unusable|terrible|awful|flaky|dodgy)")
NEVER_WEAK = (rf"(?:(?:don'?t|do not|doesn'?t|does not|won'?t|never|wouldn'?t)\s+(?:want|like|let|allow|need)\s+|without\s+)(?:it\s+for\s+)?{_SIGW}\s+(?:to\s+)?(?:ever\s+)?{_WEAK}"
              rf"|{_SIGW}\s+(?:(?:to|should|must|may|can|will|would|shall)\s+)?(?:never|not ever|shouldn'?t|mustn'?t|won'?t|can'?t|cannot|doesn'?t|does not|should not|must not|will not)\s+(?:ever\s+)?{_WEAK}")
#: cells with no signal named as somewhere not to walk ("avoid cells with no signal", "without walking through dead
#: zones", "I don't want to pass through any cells with no signal"), or the metres walked there minimised ("the fewest
#: metres in cells with no signal", "as little walking outside coverage as possible", "minimise the distance where I'd
#: have no coverage"): the coverage objective at the default floor, never an area to avoid
_NOSIG = r"(?:signal|coverage|reception|service|bars|network|connectivity)"
_CELLS = r"(?:cells?|areas?|zones?|spots?|places?|parts?|stretch(?:es)?|streets?|squares?|anything|anywhere|everything|somewhere)"
_NOSIG_PLACE = (rf"(?:{_CELLS}\s+(?:with\s+no|without|with\s+zero|lacking|with\s+no\s+usable|with\s+(?:bad|poor|weak|low|patchy|spotty))\s+{_NOSIG}|no[- ]{_NOSIG}\s+{_CELLS}"
                rf"|{_NOSIG}[- ]less\s+{_CELLS}|dead[- ]?(?:zones?|spots?|areas?|cells?))")
NO_SIGNAL_AREAS = (rf"(?:avoid(?:ing|s)?|without|skip(?:ping)?|not|never|(?:stay(?:ing|s)?|keep(?:ing|s)?(?:\s+me|\s+us)?|steer(?:ing)?)\s+(?:clear\s+of|away\s+from|out\s+of)|(?:do\s+not|don'?t|won'?t|never)\s+(?:want\s+to\s+|wanna\s+|like\s+to\s+)?)\s*"
                   rf"(?:(?:walk(?:ing)?|go(?:ing)?|pass(?:ing)?|cross(?:ing)?|be(?:ing)?|end(?:ing)?\s+up|(?:take|lead|send|route|bring)\s+(?:me|us))\s+(?:through|into|in|across|via)\s+)?"
                   rf"(?:the\s+|any\s+)?{_NOSIG_PLACE}(?:\s+(?:as much as possible|where possible|if possible|if you can))?"
                   rf"|(?:fewest|least|minimum|minimal|minimi[sz]e|minimi[sz]ing|reduce|reducing|as little|as few|less)\s+(?:the\s+)?(?:amount\s+of\s+)?"
                   rf"(?:metres|meters|distance|time|walking|steps|stretch(?:es)?|length|parts?)\s+(?:as\s+possible\s+)?(?:spent\s+|walked\s+)?"
                   rf"(?:(?:in|through|within|across)\s+(?:the\s+|any\s+)?{_NOSIG_PLACE}|(?:outside|out\s+of|without|with\s+no)\s+(?:the\s+|any\s+)?{_NOSIG}"
                   rf"|(?:where|in which|during which)\s+(?:i'?d|i\s+would|i'?ll|i\s+will|we'?d|i|we|you'?d|my\s+phone\s+would)\s+(?:have|get|be)\s+(?:no|without|out\s+of)\s+{_NOSIG})"
                   rf"(?:\s+as\s+possible)?"
                   # "the lowest exposure to dead zones", "minimise how far I walk with no signal"
                   rf"|(?:lowest|least|minimal|minimum|smallest|less|little|reduced?)\s+exposure\s+to\s+(?:the\s+|any\s+)?{_NOSIG_PLACE}"
                   rf"|(?:minimi[sz]e|minimi[sz]ing|reduce|reducing|cut|limit)\s+how\s+(?:far|much|long)\s+(?:i|we|you)\s+(?:have\s+to\s+|need\s+to\s+)?"
                   rf"(?:walk|go|am|are|spend)\s+(?:with\s+no|without|outside(?:\s+of)?|out\s+of)\s+(?:the\s+|any\s+)?{_NOSIG}")
_OBJECTIVE_PATTERNS = [
    ("coverage", NEVER_WEAK),
    ("paper", r"algorithm\s*1(?:\s*\)?\s+(?:from|of|in)\s+the\s+(?:[a-z]+\s+)?paper)?|(?:the\s+)?paper'?s?\s+algorithm\s*1|(?:from|of|in|by)\s+the\s+(?:reference\s+|original\s+|"
              r"cited\s+|source\s+|research\s+|ctmap\s+|underlying\s+)?paper|(?:the\s+)?(?:(?:reference|original|cited|source|research|underlying)\s+)?paper'?s?\s+(?:algorithm|method|objective|route|approach|technique|procedure|strategy|rule)|modified dijkstra"
              r"|(?:the\s+)?(?:algorithm|method|approach|objective)\s+(?:from|of|in)\s+the\s+paper"
              r"|(?:the\s+way|as|like)\s+the\s+(?:reference\s+|original\s+|cited\s+|source\s+|research\s+)?paper\s+(?:does|did|describes|defines)(?:\s+it)?"),
    ("widest", WIDEST_GENERAL + r"|maximin|max[- ]min|(?:maximi[sz](?:e|es|ed|ing)|best|highest|strongest|largest|max(?:imum)?)\s+(?:the\s+)?(?:weakest|minimum|min|worst(?:[- ]case)?|lowest|bottleneck)(?:\s+(?:signal|rss|rssi|rsrp|dbm|point|link|reception))?(?:\s+(?:level|strength))?"
               r"|(?:the\s+)?(?:weakest|worst(?:[- ]case)?|lowest|minimum)\s+(?:signal|rss|reception|point|link)?\s*(?:level\s+|strength\s+)?"
               r"(?:is|be|being|stays?|remains?|has|gets|with)\s+(?:the\s+)?(?:highest|strongest|best|largest|maximal|maximum|most signal|"
               r"as (?:high|strong|good) as possible)"
               r"|bottleneck|widest"
               r"|(?:the\s+)?(?:weakest|worst|lowest|minimum)(?:-case)?\s+(?:(?:signal|point|spot|link|stretch|part|segment|section|"
               r"reception|coverage|of|the|on|along|route|way|case)\s+){0,4}"
               r"(?:(?:should|must|has to|needs to|to)\s+)?(?:(?:be|stay|remain|is)\s+)?as\s+(?:strong|high|good)\s+as\s+possible"
               r"|(?:keep|keeps|make|makes|keeping|making)\s+(?:the\s+)?(?:weakest|worst(?:[- ]case)?|lowest)\s+(?:[a-z]+\s+){0,4}(?:as\s+)?(?:strong|high|good)(?:\s+as\s+possible)?"),
    ("coverage", r"(?:avoid(?:ing|s)?|minimi[sz]e|minimi[sz]ing|fewest|least|no|without|skip(?:ping)?|dodg(?:e|es|ing))\s+(?:the\s+)?(?:any\s+)?(?:(?:worst|biggest|major|main)\s+)?(?:signal\s+)?dead[- ]?(?:zones?|spots?|areas?)|"
                 r"(?:never|not|no) more than (?:a few|several|some|a couple of)\s+(?:metres|meters|steps|seconds|moments) (?:without|with no|with (?:poor|weak|bad|low)) (?:signal|coverage|reception|connection)|"
                 r"(?:least|lowest|smallest|minimal|minimum)\s+(?:chance|risk|likelihood|probability|number)\s+of\s+(?:a\s+|any\s+|hitting\s+(?:a\s+)?)?(?:signal\s+)?dead[- ]?(?:zones?|spots?|areas?)|"
                 r"(?:avoid(?:ing|s)?|minimi[sz]e|minimi[sz]ing|fewest|least|no|without|as little|as few|little|less|minimal|reduce|reducing)\s+(?:the\s+)?(?:any\s+)?"
                 r"(?:(?:signal|coverage|network|reception)\s+(?=(?:black|blind)[- ]?spots?))?(?:dead[- ]?zones?|outages?|coverage (?:holes?|gaps?)|signal (?:holes?|gaps?|loss)|no[- ](?:signal|coverage|reception) (?:areas?|zones?|spots?)|(?:black|blind)[- ]?spots?|"
                 r"(?:weak|poor|bad|low)[- ](?:signal|coverage|reception)(?: (?:areas?|zones?|spots?|patches))?|weak (?:spots?|areas?|zones?|patches)|"
                 r"(?:signal |radio )?shadows?|shadowed areas?|blockages?|drop[- ]?outs?|disconnections?|"
                 r"(?:metres|meters|time|distance)(?: spent| walked)? (?:without|below|out of|with no|in) (?:(?:weak|poor|bad|low) )?(?:signal|coverage|reception|dead[- ]?(?:zones?|spots?))|"
                 r"(?:metres|meters|distance|stretches|time) (?:of|with) (?:weak|poor|bad|low|no|patchy|spotty) (?:signal|coverage|reception)|"
                 r"(?:areas?|zones?|spots?|places?|parts?|stretches|stretch) (?:without|with no|with (?:poor|weak|bad|low)|lacking) (?:signal|coverage|reception|connectivity|bars|service|network|data))"
                 r"|(?:fewest|least|minimum|minimi[sz]e|minimi[sz]ing|reduce|reducing|as little|as few|less)\s+(?:the\s+)?(?:metres|meters|distance|time|walking)\s+(?:spent\s+|walked\s+)?"
                 r"(?:below|under|beneath)\s+(?:the\s+threshold|the\s+floor|it|that|this|that level|this level)|outage[- ]aware|coverage[- ]aware"
                 r"|(?:avoid(?:ing|s)?|skip(?:ping)?|no|without|not through|not via)\s+(?:the\s+|any\s+)?(?:places?|areas?|spots?|parts?|stretch(?:es)?|streets?|zones?|sections?)\s+"
                 r"(?:where|with|in which)\s+(?:the\s+|my\s+)?(?:signal|coverage|reception|connection|network|5g|4g)\s+(?:disappears|drops|dies|fails|vanishes|"
                 r"cuts out|goes|is (?:weak|poor|bad|low|gone|patchy|spotty|lost)|gets (?:weak|bad|lost)|is lost)"
                 r"|(?:keep|keeping|stay|staying|remain|remaining)\s+(?:me\s+|us\s+)?(?:on(?:\s+the)?\s+(?:network|internet|line)|online|connected)"
                 r"|(?:avoid(?:ing|s)?|without|no|never|not|don'?t|do not|won'?t)\s+(?:ever\s+)?los(?:e|ing|s)\s+(?:the\s+|my\s+|any\s+|our\s+)?"
                 r"(?:signal|connection|connectivity|coverage|reception|network|5g|4g|lte|data|internet)"
                 r"|(?:keep|keeping|stay|staying|stays|remain|remaining)\s+(?:me\s+|us\s+|it\s+|the\s+(?:route|walk|path)\s+)?(?:(?:entirely|fully|completely|always|wholly)\s+)?(?:(?:with)?in|inside)\s+(?:the\s+)?(?:network\s+)?(?:coverage|range|signal range)"
                 r"|(?:never|not|don'?t|won'?t|without|no)\s+(?:ever\s+)?(?:be(?:ing)?\s+|go(?:ing)?\s+|get(?:ting)?\s+|fall(?:ing)?\s+|drift(?:ing)?\s+|end(?:ing)? up\s+)?"
                 r"(?:out of|outside(?:\s+of)?)\s+(?:the\s+)?(?:network\s+)?(?:coverage|range|signal|reception)"),
    ("coverage", NO_SIGNAL_AREAS),
    ("balanced", rf"(?:balanced|balance|trade[- ]?off|compromise|good mix|middle ground|happy medium|sweet spot|middle way|golden mean)(?:\s+(?:(?:route|path|way|option)\s+)?"
                 rf"(?:(?:between|of|for|in)\s+)?{_PAIR})?"
                 rf"|(?:balancing|balances|trading[- ]off|trades? off|compromising|(?:a\s+)?mix)\s+(?:(?:between|of|for|in)\s+)?{_PAIR}"
                 rf"|(?:equal|even|same|fifty[- ]fifty)\s+(?:weight(?:ing)?|importance|priority|emphasis|attention)\s+(?:(?:on|to|for|between|of)\s+)?{_PAIR}"
                 rf"|weigh(?:s|ing)?\s+{_PAIR}(?:\s+(?:equally|evenly|the same))?"
                 r"|best of both"
                 # "a middle ground between shortest and best-signal", "something in between": the two objectives compared
                 rf"|{_LEN2}\s+(?:vs\.?|versus|against)\s+(?:the\s+)?{_SIG2}|{_SIG2}\s+(?:vs\.?|versus|against)\s+(?:the\s+)?{_LEN2}"  # "distance vs reception"
                 rf"|between\s+{_PAIR2}|(?:(?:something|somewhere|a\s+route|a\s+path|one)\s+)in[- ]between(?=\s*(?:$|[.,;!?|]))"),
    ("inverse-signal", r"(?:strongest|best|highest|maximum|maximal|max|strong|good|great|excellent|most|decent|okay|ok|acceptable|adequate|solid|reasonable|"
                       r"some|a bit of|a little|at least some|"
                       r"maximi[sz](?:e|ed|ing)(?:\s+the)?)\s*[- ]?(?:possible\s+)?(?:average\s+|mean\s+)?(?:signal|reception|coverage|connectivity|connection|rssi|rsrp|rss|network|5g|4g|lte|mmwave|bars|received power|received signal)(?:\s+strength|\s+quality|[- ]friendly|[- ]rich)?"
                       r"|as much (?:signal|reception|coverage|signal strength) as (?:possible|you can|it can)|best[- ]connected|(?:best|better|well)[- ]covered|most (?:reliable|stable|robust|connected)|well[- ]connected|strongest|signal[- ]aware|connectivity[- ]aware|signal[- ]optimi[sz]ed"),
    ("shortest", r"time is (?:of the essence|tight|limited|money)|every (?:single\s+)?(?:second|minute|moment) (?:counts|matters)|"
                 r"(?:a|my|the|our)\s+(?:train|bus|flight|tram|ferry|plane|boat|connection)\s+to\s+catch|right away|straight away|(?:got to|gotta|have to|need to) run|"
                 r"(?:i|we)\s+(?:have|'ve got|got)\s+no time|there'?s no time|the sooner the better|sooner rather than later|in a pinch|"
                 r"on the double|chop chop|(?:it'?s|this is)\s+(?:really\s+|very\s+|super\s+)?urgent|urgent(?:ly)?|(?:an\s+)?emergency|(?:short on|pressed for) time|no time to (?:lose|waste)|shortest|quickest|fastest|(?:as\s+)?quickly(?:\s+as\s+possible)?|as fast as possible|most direct|(?:direct|short)\s+(?:route|path|way)|(?:smallest|lowest|least|minimal|minimum)[\s-]+(?:possible\s+)?(?:total\s+)?(?:walking[\s-]+|travel[\s-]+)?(?:distance|length)|as short as possible|fewest (?:metres|meters|steps)(?!\s+(?:in|below|under|without|with no|out of|of weak|of poor|of bad|of low|of no|with))|least (?:amount of )?walking"),
]
#: an objective named by its own name after a field word ("objective: coverage", "mode = widest")
NAMED_OBJECTIVE = re.compile(r"\b(?:(?:objective|obj|mode|goal|criterion|metric|optimi[sz]e for|cost)\s*[:=]?\s*"
                             r"(shortest|coverage|widest|balanced|inverse[- ]signal|paper)|(inverse[- ]signal)(?:\s+(?:cost|objective|metric|mode))?"
                             r"|(shortest|coverage|widest|balanced)\s+(?:objective|cost|metric|mode))\b")
#: a field word for the objective with a value that names none ("objective: fun", "obj=cheapest"): refused by name
FIELD_OBJECTIVE = re.compile(r"\b(?:objective|obj|criterion|metric|optimi[sz]e for)\s*[:=]\s*([a-z][a-z'\-]*)")
OBJECTIVE_RES = [(name, re.compile(rf"\b(?:{pat})\b")) for name, pat in _OBJECTIVE_PATTERNS]
# "I prefer good signal over speed": the objective after "over" is the one given up (removed, with a note)
PREFER_OVER = re.compile(r"\b((?:prefer(?:s|red|ring)?|prioriti[sz](?:e|es|ed|ing)|favou?r(?:s|ed|ing)?|put(?:s|ting)?)\b.{1,60}?)\s+(?:over|to|rather than|instead of|more than|before|above|ahead of)\s+"
                         r"(?:the\s+)?(?:speed|distance|length|time|shortness|being (?:fast|quick|short)|"
                         r"(?:a\s+)?short(?:er|est)?\s+(?:routes?|paths?|walks?|ways?|one)|fast(?:er|est)?\s+(?:routes?|paths?|one))\b")
# "speed matters more than signal": the first is the objective, the second given up
_LEN_W = r"(?:speed|time|distance|length|being (?:fast|quick)|getting there (?:fast|quickly)|a short(?:er)? (?:walk|route))"
_SIG_W = r"(?:(?:the\s+|my\s+)?(?:signal|reception|coverage|connectivity|connection)(?:\s+(?:strength|quality))?)"
MATTERS_MORE = re.compile(rf"\b(?:(?P<len>{_LEN_W})|(?P<sig>{_SIG_W}))\s+(?:matters|counts|is|are)\s+(?:much\s+|far\s+|way\s+|a lot\s+)?"
                          rf"(?:more(?:\s+important)?|the priority)(?:\s+to\s+(?:me|us))?\s+(?:than|over)\s+(?:the\s+)?(?(len){_SIG_W}|{_LEN_W})\b"
                          rf"|\b(?:(?P<len2>{_LEN_W})|{_SIG_W})\s+(?:over|before|ahead of|rather than|instead of)\s+(?:the\s+)?(?(len2){_SIG_W}|{_LEN_W})\b"
                          rf"|\b(?:(?P<len3>{_LEN_W})|{_SIG_W})\s+first\s*[,;]?\s*(?:and\s+|then\s+)?(?(len3){_SIG_W}|{_LEN_W})\s+(?:second|next|after|later)\b")
# "not too long", "without a big detour": length matters too; with a signal objective the reader plans a balance
SOFT_LENGTH = re.compile(r"\b(?:(?:not|never|nothing|n't|doesn't|does not|isn't|is not|shouldn't|should not|won't|will not|don't|do not|mustn't)(?:\s+(?:get|be|become|end up|go|grow|turn out|make it|make the (?:route|walk|trip)))?(?:\s+being)? (?:too|overly|very|that|excessively|crazy) (?:long|far|roundabout)|"
                         r"(?:without going|not going|without|not)\s+(?:too\s+)?far\s+out of (?:the|my|our) way|"
                         r"(?:without|not|no) (?:a |too much of a |too big a |much of a )?(?:big |long |large |huge |major )?detours?|"
                         r"(?:a |with |only )?(?:small|little|slight|short|minor|modest) detours?(?: only)?|"
                         # "a bit longer is fine", "not the absolute shortest": near the shortest, not it
                         r"(?:a\s+(?:bit|little|tad)|slightly|somewhat)\s+(?:longer|further|farther)\s+(?:is|would be|'s)\s+(?:fine|ok|okay|acceptable|alright|no problem)|"
                         r"not\s+(?:necessarily\s+)?the\s+(?:absolute|very|strict(?:ly)?)\s+shortest|"
                         r"(?:a\s+(?:little|bit)|slightly|somewhat)\s+out\s+of\s+(?:my|the|our)\s+way|"
                         # "don't make me walk forever", "without walking for ages"
                         r"(?:(?:don'?t|do not|not)\s+(?:make|have)\s+(?:me|us)|without\s+(?:me\s+)?)\s*walk(?:ing)?\s+(?:forever|for ages|for miles|miles|too far|too long)|"
                         # "without walking much further", "not having to go a lot longer"
                         r"(?:without|not|no)\s+(?:having\s+to\s+)?(?:walk(?:ing)?|go(?:ing)?)\s+(?:much|too much|a lot|way|far|very much)\s+(?:further|farther|longer|more))\b")
UNSUPPORTED = re.compile(r"\b(?:weakest|worst|poorest|lowest(?!\s+(?:risk|chance|likelihood|probability|odds)\b)|longest|slowest)\b(?:\s+(?:signal|route|path|coverage|reception))?")
OBJECTIVE_WORDS = {
    "inverse-signal": "the strongest signal", "widest": "the best weakest-point signal", "shortest": "the shortest route",
    "coverage": "the fewest metres below the signal threshold", "balanced": "a balance of length and signal",
    "paper": "the paper's Algorithm 1",
}

# ---------------------------------------------------------------- pass 4: endpoints
START_KW = ["src", "starting from", "starting at", "start from", "start at", "start in", "starting point", "start point", "beginning at",
             "begin at", "leaving from", "leave from", "departing from", "depart from", "i'm at", "i am at", "we're at",
             "standing at", "waiting at", "sitting at", "located at",
             "we are at", "currently at", "my current location", "my location", "current location", "my position",
             "current position", "origin", "departure point", "departure", "from", "leaving", "departing", "start"]
END_KW = ["dst", "dest", "ending at", "end at", "end up at", "end point", "endpoint", "ending point", "arriving at", "arrive at", "heading to", "headed to", "heading for",
           "destination", "arrival point", "arrival", "finish point", "finishing point", "finish", "towards", "toward", "into", "until", "till", "reaching", "reach", "be at", "to", "end"]
SUPPORTED_NOT = ["and back", "round trip", "return trip", "and return", "there and back", "loop", "then back", "back again"]
# via points and areas to avoid: phrases rewritten to the role words "avoid" and "via" before the
# endpoints pass ("not through X", "keep away from X", "without passing X" -> avoid X; "passing by X",
# "by way of X", "stopping at X" -> via X)
AVOID_RE = re.compile(r"\b(?:(?:do not|don'?t|does not|doesn'?t|won'?t|will not|shouldn'?t|should not|mustn'?t|must not|never|not|without|no)\s+(?:[a-z']+\s+){0,2}?(?:anywhere\s+)?"
                      r"(?:through|via|past|by|near|across|along|down|into|inside|enter(?:ing)?|pass(?:ing)?(?:\s+(?:by|through|past|along))?|cross(?:es|ing)?)"
                      r"|(?:keep|keeps|keeping|stay|stays|staying|steer|steers|steering)\s+(?:well\s+)?(?:away\s+from|clear\s+of|out\s+of|off)"
                      r"|(?:go|going|walk|walking|route|routing|detour|detouring|steer|steering|head|heading|loop|looping)\s+around"
                      r"|(?:skirt|skirting|skirts)(?:\s+around)?|(?:dodge|dodging|dodges)"
                      r"|(?:avoid|avoiding|avoids|bypass|bypassing|skip|skipping|exclude|excluding|except|circumvent|circumventing)"
                      r"(?:\s+(?:going|passing|walking)\s+(?:through|past|by|near))?)\b")
VIA_RE = re.compile(r"\b(?:(?:(?:go|goes|going|walk|walks|walking|travel|travelling|traveling)\s+)?by way of|(?:passing|passes|passed|pass|going|goes|go|walking|walks|walk|cutting|cuts|cut)\s+"
                    r"(?:by|through|past|via)|"
                    r"(?:stopping|stop|swinging|swing|popping|pop|calling|call)\s+(?:first\s+|briefly\s+)?(?:off\s+|in\s+)?(?:at|by|in|into|round|over at)"
                    r"(?!\s+(?:the\s+same\s+time|the\s+moment|the\s+time|once|all\b|night|noon|midnight|the\s+end|\d))|"
                    r"(?:dropping|drop)\s+(?:off\s+at|in\s+at|by|in|into)|"
                    r"(?:with|make|making)\s+(?:a\s+|one\s+|two\s+|some\s+|a few\s+|several\s+)?(?:quick\s+|short\s+|brief\s+|little\s+)?(?:stops?|stopovers?|pit stops?|layovers?)\s+(?:at|by|in)|via|through|passing|past|including|pass|"
                    r"visit(?:ing)?(?=\s[^,.;!?|]*?\b(?:on the way|along the way|en route|on my way)\b))\b")
# "along the streets", "stick to the streets": routes follow the walkable streets already; read as a no-op
STREETS_RE = re.compile(r"\b(?:(?:along|on|using|use|via|by|through|stick(?:ing)?\s+to|keep(?:ing)?\s+to|stay(?:ing)?\s+on|"
                        r"follow(?:ing)?|only\s+on|only\s+use)\s+(?:the\s+)?(?:public\s+|city\s+)?"
                        r"(?:streets|roads|sidewalks|pavements|footpaths|street\s+network|road\s+network|street\s+grid)"
                        r"|(?:street|road)[- ](?:network|level|routing|grid)\s+(?:mode|routing|only))\b")
HARD_STOP = {",", ".", ";", "!", "?", ":", "|", "(", ")"}
PLACE_FILLER = {"point", "location", "position", "coordinates", "coordinate", "cell", "spot", "place", "the", "a",
                 "an", "at", "my", "our", "metres", "meters", "m", "local", "coords", "coord", "grid", "pos", "pt", "loc"}
FILLER = set("""
find show give get me us a an the my our path paths route routes way walk walking go going navigate navigation
directions direction please pls can could would will you i we want wants need needs like what whats is are be s
how do does should take bring lead guide plan compute calculate suggest recommend tell which there here one option
trip journey with while using use along all whole entire time times throughout at of for on by in that has have
having and also keeping keep staying stay signal coverage mmwave data connection connectivity reception network 5g
wireless radio rss level strength point location position coordinates coordinate cell place spot metres meters m
now today hey hi ok okay thanks thank pedestrian possible as it this best good nice optimal optimised optimized ideal
preferred quality so just what's where's but run keeps gives has offers let lets let's am i'd id i'm im some
any kindly pick choose footpath sidewalk foot then finally only
""".split())
