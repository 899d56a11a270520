"""The offline query reader: 60+ hand-written queries with expected requests, 30 it must refuse."""

import numpy as np
import pytest

from ctmap.errors import CTMapError, NotUnderstood
from ctmap.semantic.parser import match_landmark, normalize, parse_query
from ctmap.semantic.request import RouteRequest
from ctmap.twin.model import Landmark

ORIGIN_UTM = (385000.0, 6671000.0)  # EPSG:32635 (UTM 35N, Helsinki)


def _walkable_near(twin, x, y):
    iy, ix = np.nonzero(twin.walkable)
    k = np.argmin((ix + 0.5 - x) ** 2 + (iy + 0.5 - y) ** 2)
    return (float(ix[k] + 0.5), float(iy[k] + 0.5))


def landmark_twin():
    """The synthetic twin with named places (accents, aliases, kinds) and a UTM georeference."""
    from ctmap.twin.synthetic import synthetic_twin

    t = synthetic_twin(nx=120, ny=90, n_buildings=10, n_bs=3, seed=0)
    extra = [
        ("Central Railway Station", "station", (30, 30), ["Rautatieasema", "Helsinki Central"]),
        ("Ateneum Art Museum", "museum", (60, 45), []),
        ("Café Ekberg", "cafe", (10, 80), []),
        ("Kiasma", "museum", (95, 8), ["Museum of Contemporary Art"]),
        ("Old Market Hall", "market", (110, 60), ["Vanha kauppahalli"]),
        ("Kamppi Chapel", "chapel", (5, 5), []),
        ("Sokos Hotel Torni", "hotel", (50, 85), ["Torni"]),
    ]
    for name, kind, (x, y), aliases in extra:
        t.landmarks.append(Landmark(name, kind, (x, y), _walkable_near(t, x, y), aliases))
    t.manifest["crs"] = {"epsg": "EPSG:32635", "origin_utm_m": list(ORIGIN_UTM)}
    return t


@pytest.fixture(scope="module")
def twin():
    return landmark_twin()


def lm(twin, name):
    return next(tuple(l.cell_m) for l in twin.landmarks if l.name == name)


S, E = "start", "end"
# (query, start, end, objective, threshold_dbm, max_detour, landmarks); points as (x, y) or a landmark name
CASES = [
    ("Find the strongest-signal path from (40, 60) to (62, 41)", (40, 60), (62, 41), "inverse-signal", None, None),
    ("strongest signal route from (4,5) to (100,80)", (4, 5), (100, 80), "inverse-signal", None, None),
    ("from 40 60 to 62 41 with the best signal", (40, 60), (62, 41), "inverse-signal", None, None),
    ("Best-connected path from x=10 y=12 to x=90 y=70", (10, 12), (90, 70), "inverse-signal", None, None),
    ("most reliable signal from [3, 4] to [110, 85]", (3, 4), (110, 85), "inverse-signal", None, None),
    ("Route from (12.5, 7.25) to (80, 33) maximising signal strength", (12.5, 7.25), (80, 33), "inverse-signal", None, None),
    ("I need a well-connected route from (1, 1) to (119, 89)", (1, 1), (119, 89), "inverse-signal", None, None),
    ("Show me the path with the strongest reception from x: 5, y: 6 to x: 70, y: 80", (5, 6), (70, 80), "inverse-signal", None, None),
    ("Could you give me a route with good coverage from (20 m, 30 m) to (40 m, 50 m)?", (20, 30), (40, 50), "inverse-signal", None, None),
    ("Strongest 5G signal: (15, 15) to (105, 75)", (15, 15), (105, 75), "inverse-signal", None, None),
    ("FIND THE STRONGEST SIGNAL PATH FROM (40, 60) TO (62, 41)", (40, 60), (62, 41), "inverse-signal", None, None),
    ("connectivity-aware route starting at (2, 3) ending at (60, 70)", (2, 3), (60, 70), "inverse-signal", None, None),
    ("to (62, 41) from (40, 60), strongest signal please", (40, 60), (62, 41), "inverse-signal", None, None),
    ("shortest path from (40, 60) to (62, 41)", (40, 60), (62, 41), "shortest", None, None),
    ("What's the quickest way from (10, 10) to (90, 20)?", (10, 10), (90, 20), "shortest", None, None),
    ("fastest route from 5 5 to 100 80", (5, 5), (100, 80), "shortest", None, None),
    ("most direct route from [1,2] to [3,40]", (1, 2), (3, 40), "shortest", None, None),
    ("How do I get from x=1 y=1 to x=50 y=60 as short as possible", (1, 1), (50, 60), "shortest", None, None),
    ("Take me to (90, 10) from (10, 80), shortest", (10, 80), (90, 10), "shortest", None, None),
    ("from (40, 60) to (62, 41) staying above -90 dBm", (40, 60), (62, 41), "coverage", -90.0, None),
    ("route from (5, 5) to (100, 80) that never drops below -95 dBm", (5, 5), (100, 80), "coverage", -95.0, None),
    ("keep the signal above −85 dBm from (10, 10) to (20, 80)", (10, 10), (20, 80), "coverage", -85.0, None),
    ("from (3, 3) to (60, 60), -100 dBm or better the whole way", (3, 3), (60, 60), "coverage", -100.0, None),
    ("strongest signal from (10, 10) to (100, 70), at least -92.5 dBm", (10, 10), (100, 70), "coverage", -92.5, None),
    ("shortest route from (1, 80) to (110, 5) with minimum signal -88 dBm", (1, 80), (110, 5), "coverage", -88.0, None),
    ("from (40, 60) to (62, 41) avoiding dead zones", (40, 60), (62, 41), "coverage", None, None),
    ("route from (8, 8) to (112, 80) with the fewest outages", (8, 8), (112, 80), "coverage", None, None),
    ("from (8, 8) to (60, 30) avoiding weak signal", (8, 8), (60, 30), "coverage", None, None),
    ("from (9, 9) to (61, 31) avoiding radio shadows, at least -95 dBm", (9, 9), (61, 31), "coverage", -95.0, None),
    ("strongest signal from (40, 60) to (62, 41) but no more than 20% longer", (40, 60), (62, 41), "inverse-signal", None, 0.2),
    ("from (1, 1) to (100, 80), at most 15 percent longer than the shortest route", (1, 1), (100, 80), "inverse-signal", None, 0.15),
    ("best signal within 30% of the shortest path from (5, 60) to (110, 20)", (5, 60), (110, 20), "inverse-signal", None, 0.3),
    ("good reception from (2, 2) to (60, 88) with a detour of at most 10%", (2, 2), (60, 88), "inverse-signal", None, 0.1),
    ("from (10, 10) to (80, 80): no more than 1.5 times the shortest", (10, 10), (80, 80), "inverse-signal", None, 0.5),
    ("balanced route from (3, 4) to (50, 60), at most 10% longer", (3, 4), (50, 60), "balanced", None, 0.1),
    ("from (10, 10) to (80, 80) staying above -90 dBm and no more than 25% longer", (10, 10), (80, 80), "coverage", -90.0, 0.25),
    ("balanced route from (40, 60) to (62, 41)", (40, 60), (62, 41), "balanced", None, None),
    ("a good trade-off between distance and signal from (1, 2) to (90, 60)", (1, 2), (90, 60), "balanced", None, None),
    ("compromise path from 20 20 to 100 70", (20, 20), (100, 70), "balanced", None, None),
    ("maximise the weakest signal from (5, 5) to (95, 85)", (5, 5), (95, 85), "widest", None, None),
    ("bottleneck route from (10, 20) to (30, 40)", (10, 20), (30, 40), "widest", None, None),
    ("the paper's algorithm from (40, 60) to (62, 41)", (40, 60), (62, 41), "paper", None, None),
    ("run Algorithm 1 from (1, 1) to (9, 9)", (1, 1), (9, 9), "paper", None, None),
    ("route from (40, 60) to (62, 41)", (40, 60), (62, 41), "inverse-signal", None, None),
    ("(40, 60) to (62, 41)", (40, 60), (62, 41), "inverse-signal", None, None),
    ("start: (1, 2), end: (3, 4), shortest", (1, 2), (3, 4), "shortest", None, None),
    ("origin (5, 6) destination (7, 8)", (5, 6), (7, 8), "inverse-signal", None, None),
    # landmarks
    ("strongest signal from the station to Kiasma", "Central Railway Station", "Kiasma", "inverse-signal", None, None),
    ("from central railway station to ateneum art museum, shortest", "Central Railway Station", "Ateneum Art Museum", "shortest", None, None),
    ("From Cafe Ekberg to the Old Market Hall", "Café Ekberg", "Old Market Hall", "inverse-signal", None, None),
    ("from café ekberg to kiasma", "Café Ekberg", "Kiasma", "inverse-signal", None, None),
    ("from Cafe Ekbreg to Kiasma", "Café Ekberg", "Kiasma", "inverse-signal", None, None),
    ("best signal from the Ateneum to the market hall", "Ateneum Art Museum", "Old Market Hall", "inverse-signal", None, None),
    ("from Rautatieasema to Vanha Kauppahalli", "Central Railway Station", "Old Market Hall", "inverse-signal", None, None),
    ("between Kamppi Chapel and Sokos Hotel Torni, balanced", "Kamppi Chapel", "Sokos Hotel Torni", "balanced", None, None),
    ("from the chapel to the hotel avoiding outages", "Kamppi Chapel", "Sokos Hotel Torni", "coverage", None, None),
    ("Kiasma to the station, quickest", "Kiasma", "Central Railway Station", "shortest", None, None),
    ("from building a to Building C", "Building A", "Building C", "inverse-signal", None, None),
    ("from bulding d to building e, strongest signal", "Building D", "Building E", "inverse-signal", None, None),
    ("from the museum of contemporary art to torni staying above -95 dBm", "Kiasma", "Sokos Hotel Torni", "coverage", -95.0, None),
    ("from (40, 60) to the station, strongest signal", (40, 60), "Central Railway Station", "inverse-signal", None, None),
    ("from Kiasma to (10, 40) no more than 20% longer", "Kiasma", (10, 40), "inverse-signal", None, 0.2),
    ("I'm at the old market hall, take me to Kamppi chapel with the best coverage", "Old Market Hall", "Kamppi Chapel", "inverse-signal", None, None),
    ("navigate to the ateneum from the railway station", "Central Railway Station", "Ateneum Art Museum", "inverse-signal", None, None),
    ("Strongest signal path between building b and (70, 10)", "Building B", (70, 10), "inverse-signal", None, None),
    ("STATION TO KIASMA", "Central Railway Station", "Kiasma", "inverse-signal", None, None),
    ("from helsinki central to cafe ekberg, -90 dBm minimum", "Central Railway Station", "Café Ekberg", "coverage", -90.0, None),
    ("starting from Kiasma, heading to the Ateneum, shortest", "Kiasma", "Ateneum Art Museum", "shortest", None, None),
]


def _expect(twin, p):
    return (lm(twin, p), p) if isinstance(p, str) else ((float(p[0]), float(p[1])), None)


@pytest.mark.parametrize("case", CASES, ids=[c[0][:48] for c in CASES])
def test_queries_are_understood(twin, case):
    text, start, end, objective, threshold, detour = case
    (sp, sname), (ep, ename) = _expect(twin, start), _expect(twin, end)
    landmarks = {k: v for k, v in (("start", sname), ("end", ename)) if v}
    expected = RouteRequest(start=sp, end=ep, objective=objective, threshold_dbm=threshold, max_detour=detour,
                            landmarks=landmarks)
    got = parse_query(text, twin)
    assert got == expected


def test_at_least_sixty_cases():
    assert len(CASES) >= 60
    assert len({c[0] for c in CASES}) == len(CASES)


def test_latitude_longitude_forms(twin):
    from pyproj import Transformer

    tr = Transformer.from_crs("EPSG:32635", "EPSG:4326", always_xy=True)
    lon0, lat0 = tr.transform(ORIGIN_UTM[0] + 40.0, ORIGIN_UTM[1] + 60.0)
    lon1, lat1 = tr.transform(ORIGIN_UTM[0] + 62.0, ORIGIN_UTM[1] + 41.0)
    forms = [
        f"from lat {lat0:.7f}, lon {lon0:.7f} to lat {lat1:.7f}, lon {lon1:.7f}",
        f"from {lat0:.7f}°N {lon0:.7f}°E to {lat1:.7f}°N {lon1:.7f}°E, strongest signal",
        f"from latitude {lat0:.7f} longitude {lon0:.7f} to gps ({lat1:.7f}, {lon1:.7f})",
        f"from lon {lon0:.7f} lat {lat0:.7f} to (62, 41)",
    ]
    for q in forms:
        r = parse_query(q, twin)
        assert r.start == pytest.approx((40.0, 60.0), abs=0.05), q
        assert r.end == pytest.approx((62.0, 41.0), abs=0.05), q


def test_latlon_on_a_twin_without_georeference_is_refused(synthetic):
    with pytest.raises(NotUnderstood, match="not georeferenced"):
        parse_query("from lat 60.17 lon 24.94 to (10, 10)", synthetic)


def test_default_objective_is_noted(twin):
    r = parse_query("route from (40, 60) to (62, 41)", twin)
    assert r.objective == "inverse-signal" and any("default" in a for a in r.assumed)
    assert parse_query("strongest signal from (40, 60) to (62, 41)", twin).assumed == []


def test_normalize_and_matching(twin):
    assert normalize("  Café   ÉKBERG −90 ") == "cafe ekberg -90"
    assert match_landmark("building a", twin.landmarks).name == "Building A"
    assert match_landmark("building b", twin.landmarks).name == "Building B"
    assert match_landmark("the station", twin.landmarks).name == "Central Railway Station"
    assert match_landmark("park", twin.landmarks) is None
    assert match_landmark("museum", twin.landmarks) is None  # Ateneum and Kiasma: ambiguous


REFUSED = [
    "",
    "   ",
    "hello",
    "take me to the library",
    "from (40, 60)",
    "to (62, 41)",
    "from (40, 60) to",
    "(40, 60) (62, 41)",
    "from (40, 60) to 62",
    "from (40, 60) to the park",
    "from building to kiasma",
    "from the museum to the station",
    "from (40, 60) to (62, 41) via the library",
    "from (40, 60) to (62, 41) avoiding (50, 50)",
    "from (40, 60) to (62, 41) and back",
    "shortest and strongest from (40, 60) to (62, 41)",
    "weakest signal route from (40, 60) to (62, 41)",
    "longest path from (40, 60) to (62, 41)",
    "not the shortest, from (40, 60) to (62, 41)",
    "from (40, 60) to (62, 41) staying above 90 dBm",
    "from (40, 60) to (62, 41) above -90 dBm and above -80 dBm",
    "from (40, 60) to (62, 41) at most 50 m longer",
    "from (40, 60) to (62, 41) at most 20%",
    "from (40, 60) to (62, 41) in 5 minutes",
    "shortest route from (40, 60) to (62, 41), no more than 20% longer",
    "from (40, 60) to (40, 60)",
    "from the station to the station",
    "from (40, 60) from (10, 10) to (62, 41)",
    "from (40, 60, 3) to (62, 41)",
    "from here to the station",
    "from (40, 60) to (62, 41) with the fewest turns",
    "balanced route from (40, 60) to (62, 41) staying above -90 dBm",
    "from (40, 60) to (62, 41) at -90 dBm",
    "between (40, 60) and",
]


@pytest.mark.parametrize("text", REFUSED)
def test_malformed_or_ambiguous_queries_are_refused(twin, text):
    with pytest.raises(CTMapError) as e:
        parse_query(text, twin)
    assert e.value.code in ("NotUnderstood", "InvalidQuery")
    assert "understood" in e.value.message or e.value.code == "InvalidQuery" or "empty" in e.value.message


def test_refusals_are_thirty_or_more():
    assert len(REFUSED) >= 30


def test_refusal_says_what_was_understood(twin):
    with pytest.raises(NotUnderstood) as e:
        parse_query("strongest signal from (40, 60) to the library", twin)
    msg = e.value.message
    assert "library" in msg and "start (40, 60)" in msg and "strongest signal" in msg


def test_arbitrary_text_never_crashes(twin):
    """Any string: a request or a CTMapError, never another exception."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    words = st.sampled_from(["from", "to", "(40, 60)", "(62,41)", "between", "and", "the", "station", "kiasma",
                             "-90", "dBm", "20%", "longer", "shortest", "strongest", "signal", "lat", "60.17", "°N",
                             ",", "x=", "y=", "via", "not", "1.5", "times", "within", "balanced", "()", "[", "]"])
    texts = st.one_of(st.text(max_size=80), st.lists(words, max_size=14).map(" ".join))

    @settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
    @given(texts)
    def run(text):
        try:
            r = parse_query(text, twin)
        except CTMapError:
            return
        assert isinstance(r, RouteRequest) and r.start != r.end

    run()
