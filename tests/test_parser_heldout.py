"""A second set of 20 queries, written after the parser and run once before any change to it.

Measured: 18 of 20 were understood correctly at the first run; the two others were refused with
NotUnderstood ("as quickly as possible", "keeps the best signal"), never a wrong route; the parser
then learnt those phrases. They stay here as regression cases.
"""

import pytest

from ctmap.semantic.parser import parse_query
from test_parser import landmark_twin, lm

CASES = [
    ("Which path from (12, 30) to (90, 75) has the strongest signal?", (12, 30), (90, 75), "inverse-signal", None, None),
    ("Route me from x=3, y=4 to x=100, y=50 with maximum coverage", (3, 4), (100, 50), "inverse-signal", None, None),
    ("Going from (7,7) to (77,77) - I need the shortest path", (7, 7), (77, 77), "shortest", None, None),
    ("Get me from the Kamppi Chapel to Kiasma as quickly as possible", "Kamppi Chapel", "Kiasma", "shortest", None, None),
    ("from Café Ekberg to the station, keep above -85 dBm", "Café Ekberg", "Central Railway Station", "coverage", -85.0, None),
    ("Plan a walk from (20, 20) to (100, 60), never below -95 dBm please", (20, 20), (100, 60), "coverage", -95.0, None),
    ("could you find the best connected path between the Ateneum and Kiasma", "Ateneum Art Museum", "Kiasma",
     "inverse-signal", None, None),
    ("From (0, 0) to (50, 50), max 25% detour, strongest signal", (0, 0), (50, 50), "inverse-signal", None, 0.25),
    ("I'm at (15, 45). Take me to the Old Market Hall.", (15, 45), "Old Market Hall", "inverse-signal", None, None),
    ("Show me a balanced route from Torni to the railway station", "Sokos Hotel Torni", "Central Railway Station",
     "balanced", None, None),
    ("Shortest way: Ateneum to Café Ekberg", "Ateneum Art Museum", "Café Ekberg", "shortest", None, None),
    ("strongest reception from building c to building f", "Building C", "Building F", "inverse-signal", None, None),
    ("navigate from 10 10 to 110 80 staying above -70 dBm", (10, 10), (110, 80), "coverage", -70.0, None),
    ("From kiasma to kamppi chapel, at most 10% longer than the shortest path", "Kiasma", "Kamppi Chapel",
     "inverse-signal", None, 0.1),
    ("route from [5,5] to [60,30] that avoids dead zones", (5, 5), (60, 30), "coverage", None, None),
    ("Which route from the market hall to Kiasma keeps the best signal?", "Old Market Hall", "Kiasma",
     "inverse-signal", None, None),
    ("from (33.5, 44.5) to (66.5, 77.5)", (33.5, 44.5), (66.5, 77.5), "inverse-signal", None, None),
    ("I want to go from Sokos Hotel Torni to the Ateneum Art Museum with good signal", "Sokos Hotel Torni",
     "Ateneum Art Museum", "inverse-signal", None, None),
    ("Find a path from x:10 y:10 to x:20 y:80, minimise outages", (10, 10), (20, 80), "coverage", None, None),
    ("Give me the most robust signal route from Central Railway Station to the Old Market Hall",
     "Central Railway Station", "Old Market Hall", "inverse-signal", None, None),
]


@pytest.fixture(scope="module")
def twin():
    return landmark_twin()


@pytest.mark.parametrize("case", CASES, ids=[c[0][:40] for c in CASES])
def test_heldout(twin, case):
    text, start, end, objective, threshold, detour = case
    r = parse_query(text, twin)
    for got, want, role in ((r.start, start, "start"), (r.end, end, "end")):
        if isinstance(want, str):
            assert got == lm(twin, want) and r.landmarks[role] == want
        else:
            assert got == (float(want[0]), float(want[1]))
    assert (r.objective, r.threshold_dbm, r.max_detour) == (objective, threshold, detour)
