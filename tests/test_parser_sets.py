"""The reader's development sets and the held-out sets already read (issue #20), each guarded at what
the reader reaches: no wrong answer, every malformed query refused by name, no fewer right.

The second development set of issue #20 (tests/data/parser_dev2.jsonl, 161 phrasings: 136 well-formed,
25 malformed) and the third held-out set (tests/data/parser_heldout3.jsonl, 60 phrasings).

dev2 was written before the reader branch of 2026-12-22 changed the reader, and scored first
(benchmarks/parser_heldout.py): 139/161 right, 3 wrong (objective), 19 refused. The reader was then
made to generalise (a typo matcher for its vocabulary, filler that names nothing, phrase families for
objectives); one label was changed after the first score, e022 "keep my stream from buffering" to
inverse-signal as heldout2's h058 reads the same phrase. After: 160/161 right, 0 wrong, 1 refused
("I'm visiting Helsinki ...": "Helsinki" is an alias of the railway station, so a place in a clause).
heldout3 (already scored once, so no longer held out): 55/60 with 1 wrong before, 60/60 after.
dev3 (tests/data/parser_dev3.jsonl, 60: 48 well-formed, 12 malformed) was written later, against the
changed reader, to hunt what it still misread: first score 56/60, 2 wrong ("keeping 5G the whole way"
read as the default objective; "a flat route" answered), 2 refused; 60/60 after the fixes.
These guard those numbers: no wrong answer, the right count, every malformed query refused by name.

Development set 4 of issue #20 (tests/data/parser_dev4.jsonl): 311 phrasings written on 2026-12-22 for
the failure families of held-out set 6 (endpoint roles in free sentences, arrows and dashes, "the paper",
the worst-case signal, hemisphere-first and bracketed lat/lon, "minus 95 dBm", detour factors, via chains,
"stays off" / "both", asides, "N m east, M m north"), each a phrasing of its own, 63 of them malformed.

Written in eleven batches, each scored before the rules for it were written (each after the rules for the
one before): 17/51 right (1 wrong, 31 refused, 2 refusals not naming the problem; reader2 797869a), then
23/26, 23/26, 22/26, 23/26, 19/26, 21/26, 20/26, 23/26, 24/26 and 22/26 right, 0 wrong in the first nine of
those ten (the tenth answered "signal above -200 dBm", which now refuses: below any receiver's sensitivity) (in the seventh, one case
labelled malformed, "Forum -> Kappeli -> Forum -> Sokos", passes Forum twice, which the reader reads
right; it was relabelled). After: 310/311, 0 wrong; "Kappeli to Sokos and back is not needed" still
refuses ("and back" reads as a round trip). This guards it: no wrong answer, and no fewer right.

The fifth held-out set of issue #20 (tests/data/parser_heldout5.jsonl): 100 phrasings (91
well-formed, 9 malformed) written on 2026-12-22 by a helper who never read or ran the reader, before
that day's reader branch was merged; scored once before and once after it, counts only
(benchmarks/parser_heldout.py):

- before (main 2ccdc11): 82/100 right, 1 wrong (a point off the map answered), 17 refused;
- after (reader branch 8afc18d): 87/100 right (87.0 %, Wilson 95 % CI 79.0-92.2), 2 wrong (a floor in
  "-90 kg" read as dBm; a point off the map answered), 11 refused.

Its two wrong answers were then read and fixed by general rules (a unit after a unitless floor
refuses; a point off the map refuses, naming it), so from here it is development data: 89/100, 0
wrong (99/100 after the endpoint-role and phrasing rules of development set 4). The issue's goal (>= 95 % on a set the reader has not seen, 0 wrong) is not met; this guards
what the reader reaches.

The sixth held-out set of issue #20 (tests/data/parser_heldout6.jsonl): 100 phrasings (91
well-formed, 9 malformed) written blind to the reader on 2026-12-22, scored once on main 18c1b2c:
66/100 right, 2 wrong, 32 refused (benchmarks/parser_heldout.py).

Its failures were then read, so it is development data: its families were rephrased into
tests/data/parser_dev4.jsonl first and general rules written for them (:mod:`ctmap.semantic.roles`
and the phrase tables), after which it reads 100/100, 0 wrong. A set it has not seen is the measure
of the issue's goal; this guards what it reaches.

tests/data/parser_heldout7.jsonl (100, written blind on 2026-12-22) was scored once before and once
after the second reader branch of that day: 72/100 right, 1 wrong, 27 refused -> 84/100 (Wilson 95 %
CI 75.6-89.9), 1 wrong (h7-084: 'keeps the minimum signal highest' not read as widest), 15 refused.
Its failures were then read (so it is development data) and their mechanisms fixed by general rules on
the reader branch reader5 (the widest objective in general words, "with stops at", errands on the way,
"doesn't cross", avoid lists with "or", "goal <point>", "about to", head counts): 100/100, 0 wrong, guarded.

Development set 5 of issue #20 (tests/data/parser_dev5.jsonl, written on 2026-12-22 for reader5 before its
changes, in the writer's own words: typos, destination first, arrows, questions, colloquial objectives,
filler, via/avoid, lat/lon, constraints), in four batches, each scored before the rules for it were written:
79/86 right, 1 wrong ("stay in coverage" read as the default objective), 6 refused (reader on main
07679eb); then 53/60 (0 wrong, 7 refused), 47/54 (1 wrong: "keep my stream up" ignored as filler, 6
refused) and 42/51 (1 wrong: "without crossing Mannerheimintie" avoided the city bike station of that
name, 8 refused), and a fifth batch 37/44 (1 wrong: "with a quick stop by Stockmann" read as the shortest
route, 6 refused), and a sixth of 42 with the twin's rarer names, aliases and typos: 39/42, 0 wrong (two
"refused" were the writer's error: "Jungle Juice Bar" and "Pupu" are each the name of two places 300 m apart,
so they were relabelled as malformed; "Café Regatta" was refused as "'cafe' could mean several places",
now as the unknown place it is), and a seventh of 39 written against the new rules' edges: 31/39, 0 wrong,
8 refused ("Fazer Café" is also two places: relabelled; "a third more" labelled 1/3 exactly), and an eighth
of 38 in the blind sets' manner (the twin's rarer names, Swedish and English aliases, chatty asides): 37/38,
0 wrong, 1 refused ("at X and need Y"), and a ninth of 39 on colloquial objectives and constraints: 33/39,
0 wrong, 6 refused (one of them would have avoided 'Pelastusarmeija' for "avoid places where the signal
disappears": "place" matched its kind, place_of_worship). After: 448/453, 0 wrong; "Shortest path Forum Kappeli" (two names and no role word)
"moderately short but well-connected" (two objectives), "the signal to never get weak" (the model unsure)
and "the least risky route" still refuse. Degrees, minutes and seconds (60°10'12"N) are now read, so dev4's
d4-228, labelled malformed when the reader refused them, is relabelled with its latitude/longitude. The same branch took held-out
set 5 from 99/100 to 100/100 ("need Porthania" as the destination).

The eighth held-out set of issue #20 (tests/data/parser_heldout8.jsonl, 100 phrasings: 90 well-formed,
10 malformed) was written blind on 2026-12-22 by a helper who read only DESIGN.md's objectives and the
two landmark/area files, while reader5 was being written by another helper who never saw it. Scored
once before (main 07679eb): 85/100 right, 0 wrong, 15 refused; and once after reader5 (5913239): 90/100
(Wilson 95 % CI 82.6-94.5), 0 wrong, 10 refused (counts only; its failures have not been read). The goal
(>= 95 % on a blind set) is not met; this guards what the reader reaches on it.

On branch reader6 set 8 became development data (scored at the start: 90/100, 0 wrong, 10 refused; its ten
failures read and their families fixed by general rules): 100/100, 0 wrong. The same branch took dev5 from
448/453 to 453/453 (two places with no role word, trade-off wording, "the signal never gets weak", "the least
risky route for my connection", "RSS < -100 dBm never allowed").

Development set 6 (tests/data/parser_dev6.jsonl, 600 phrasings) was written on
reader6 in fifteen batches of 40, each scored before any rule for it was written (each after the rules for the
batch before): 32/40 right (2 wrong, 6 refused; the reader of main d27663c), then 35/40 (1
wrong, 4 refused), 30/40 (1 wrong, 9 refused), 31/40 (5 wrong, 4 refused) and 32/40 (1 wrong, 6 refused, 1
refusal not naming the problem), and a sixth in set 8's manner (coordinate forms, aliases, the paper,
constraints): 35/40 (1 wrong, 4 refused), and a seventh (typos of instruction words, questions, asides): 34/40
(1 wrong, 5 refused), and an eighth of near misses that must refuse and edges of the new rules: 35/40 (3
wrong: "via Kappeli" to Kappeli, "in the dark", "the signal to stay strong"; 1 refused, 1 refusal naming 'missing' where 'nothing after' was expected: d6-297's expected word corrected).
A ninth, in the blind sets' everyday mix, was scored after all the rules and given none: 39/40, 0 wrong, 1
refused ("the Danish embassy", a name the twin does not hold); a tenth (colloquial objectives and filler):
33/40 (1 wrong: "mostly short, some signal" read as the shortest; 5 refused, 1 refusal not naming the
problem); an eleventh (mixed): 34/40 (2 wrong: "to 61.0, 25.0" beside a latitude/longitude read as metres,
"a little out of my way for better coverage" as the strongest signal; 2 refused, 2 refusals naming the
problem in other words than expected, corrected); a twelfth (non-native English, technical field forms):
30/40 (3 wrong: "objective: fun" answered, "keep my GPS tracker reporting all the way" not read as coverage,
and "from Forum to to Kappeli", labelled malformed, read as meant: a label error, relabelled; 7 refused); a
thirteenth in the blind sets' everyday mix, scored after all the rules and given none: 40/40; a fourteenth
(combined constraints, name typos, priorities), labelled strictly: 29/40, 6 wrong, of which 5 were label
errors (the paper's method takes a detour limit; "Route: Forum. Destination: Kappeli."; "coverage but it's
not critical"; a floor "where possible" is the coverage objective itself; "I'm visually impaired", a
self-description, as set 7's h7-083 labels it), relabelled, and 1 real ("good coverage at the end" read as
the strongest signal; "at the end" was read as a destination cue); 4 refused; a fifteenth in the blind
sets' everyday mix: 39/40, 0 wrong, 1 refused ("avoid Kaivopiha and keep good signal"). Five labels were changed after the first score, each to the reader's documented policy: d6-113 "signal threshold -91" (a floor word before a negative level is read as dBm),
d6-159 "signal above -90 dBm and the shortest route" (a floor with the shortest route is coverage, ties by
length), d6-161 "... at 3pm" (a time of day refuses, as dev2's e160) and d6-238 "Helsinki to Kappeli"
("Helsinki" is the central station's merged alias in this twin), with d6-475 above. After: 594/600, 0 wrong; "so my navigation
app doesn't freeze", "I'm on a delivery bike... kidding, walking", "a maximum detour of 0.3x" and "keep it short
but keep my bars up" (two unmoderated asks) still refuse.

The ninth held-out set (tests/data/parser_heldout9.jsonl, 100, written blind) scored 79/100 right, 3 wrong, 18
refused before reader6 and 81/3/16 after it; on branch reader7 it became development data. Its three "wrong"
answers and one refusal were label-policy disagreements, relabelled to the reader's documented policy (a signal
floor is the coverage objective at that floor, ties by length: :mod:`ctmap.semantic.goals`, DESIGN.md's
`coverage`, as d6-159): h9-016 "Shortest route ... that never drops below -90 dBm", h9-038 (the same with
lat/lon) and h9-086 "Shortest path ... keep it at or above -85 dBm" (labelled shortest with a floor), and
h9-017 "Strongest signal ... as long as the signal never falls under -92 dBm" (labelled inverse-signal with a
floor): with those labels 84/100, 0 wrong. Its refusal families were then fixed by general rules
(tests/test_parser_mechanisms3.py): cells with no signal named as somewhere not to walk or the metres there
minimised (coverage, not an area), the weakest point "should still be decent" (widest), "the way the paper
does", "a compromise between a short route and a strong signal", "weighing X against Y", "at or above",
"the least walking where the signal is weaker than X dBm": 98/100, 0 wrong. The two left (h9-003, h9-062) ask
for a balance of length and signal with a floor, which the reader refuses by policy ("contradictory; ask for one").

Development set 7 (tests/data/parser_dev7.jsonl, 80 own phrasings on reader7: the blind sets' everyday mix and
set 9's families in new words, 10 malformed) in two batches of 40, each scored before any rule for it: 31/40
right, 1 wrong ("following the paper's approach" ignored as filler, so the default objective), 7 refused, 1
refusal not naming the problem ("avoiding the unicorn zone": 'unicorn' read as 'Western Union'); then 33/40, 0
wrong, 7 refused. After: 80/80. The first development set (tests/data/parser_dev.jsonl) had one "wrong" since
reader6: d238 "quick but with decent signal", labelled malformed when two asks always refused, is read as the
balanced trade-off, reader6's documented rule for a moderated ask beside another; relabelled so, 240/240, guarded.

The tenth held-out set (tests/data/parser_heldout10.jsonl, 100) was written blind and scored before reader7 (92/100
right, 1 wrong, 7 refused) and after it (92/1/7); on branch reader8 it became development data, its failures read and
their families fixed by general rules (tests/test_parser_mechanisms4.py: the phone's battery and the device described
as asides, so h10-011's "phone almost dead ... with the best signal" is the strongest signal; "I care most about"
before signal or length words; "no more than a 10% detour"; "go by way of"; the weakest point written with a hyphen
or a colon; "stopping first at A and then at B"), no label changed. After: 100/100, 0 wrong, 0 refused, guarded.

The eleventh held-out set (tests/data/parser_heldout11.jsonl, 100: 90 well-formed, 10 malformed) was written blind on
2026-12-22 from the labelling conventions alone (the writer read DESIGN.md, the landmark and area lists and a
conventions note, never the reader) and committed before any change to the reader. Scored once before reader9 (main
556b4bf): 94/100 right, 0 wrong, 5 refused, 1 refusal not naming the problem; and once after it (counts only, its
cases not read): 97/100 right (Wilson 95 % CI 91.5-99.0 %), 0 wrong, 3 refused, every malformed query refused naming
it. reader9 was written on development set 8 only (tests/data/parser_dev8.jsonl, 160 phrasings by a second writer under
the same conventions, 20 malformed; first reading 141/160 right, 1 wrong: "the best connection? I'll be on a video
call for the whole walk" read as coverage; 17 refused, 1 refusal quoting 'linnanmaki please' for "Linnanmäki pls"),
its families fixed by general rules (tests/test_parser_mechanisms5.py). After: dev8 160/160, no label changed. Set 11
is guarded at its after-score without its failures having been read.
"""

import pytest

from parser_eval import DATA, helsinki_reader_twin, read_set, score


@pytest.fixture(scope="module")
def twin():
    return helsinki_reader_twin()


@pytest.mark.parametrize("name,n,right", [("parser_dev2.jsonl", 161, 160), ("parser_heldout3.jsonl", 60, 60),
                                           ("parser_dev3.jsonl", 60, 60), ("parser_dev4.jsonl", 311, 310),
                                           ("parser_heldout5.jsonl", 100, 100), ("parser_heldout6.jsonl", 100, 100),
                                           ("parser_heldout7.jsonl", 100, 100), ("parser_dev5.jsonl", 453, 453),
                                           ("parser_heldout8.jsonl", 100, 100), ("parser_dev6.jsonl", 600, 594),
                                           ("parser_heldout9.jsonl", 100, 98), ("parser_dev7.jsonl", 80, 80),
                                           ("parser_dev.jsonl", 240, 240), ("parser_heldout10.jsonl", 100, 100),
                                           ("parser_dev8.jsonl", 160, 160), ("parser_heldout11.jsonl", 100, 97)])
def test_set_scores(twin, name, n, right):
    res = score(twin, read_set(DATA / name))
    assert res["n"] == n
    assert res["counts"]["wrong"] == 0, [r for r in res["rows"] if r[1] == "wrong"]
    assert res["counts"]["unclear"] == 0, [r for r in res["rows"] if r[1] == "unclear"]
    assert res["counts"]["right"] >= right, [r for r in res["rows"] if r[1] != "right"]


def test_dev2_covers_what_people_write():
    cases = read_set(DATA / "parser_dev2.jsonl")
    assert len(cases) >= 120 and sum(bool(c.get("refuse")) for c in cases) >= 20
    ok = [c for c in cases if not c.get("refuse")]
    assert {c["objective"] for c in ok} == {"inverse-signal", "coverage", "shortest", "widest", "balanced", "paper"}
    assert sum(bool(c["via"]) for c in ok) >= 5 and sum(bool(c["avoid"]) for c in ok) >= 5
    assert sum(isinstance(c["start"], dict) for c in ok) >= 5  # lat/lon
    assert sum(c["threshold_dbm"] is not None for c in ok) >= 5 and sum(c["max_detour"] is not None for c in ok) >= 5
