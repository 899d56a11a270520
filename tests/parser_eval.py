"""Scoring the offline reader on a JSONL file of phrasings (the held-out and development sets).

Not a test module: :mod:`tests.test_parser_heldout2` and ``benchmarks/parser_heldout.py`` use it.

Each line of a set is either a phrasing with its expected reading::

    {"id", "query", "start", "end", "objective", "threshold_dbm", "max_detour", "via", "avoid"}

where a place is a landmark name (its name or one of its aliases in the twin), ``[x, y]`` in local
metres, or ``{"lat", "lon"}``; ``via`` is a list of places in order and ``avoid`` a list of
landmark names; or a malformed query, ``{"id", "query", "refuse": true, "message_names": WORD}``,
whose refusal must name WORD (case-insensitive).

Outcomes: ``right`` (read exactly as expected, or refused naming WORD), ``wrong`` (a request that
differs from the expected one in an endpoint, the objective, a constraint, a via point or an
avoid area, or a request for a malformed query), ``refused`` (a well-formed query refused) and
``unclear`` (a malformed query refused without naming WORD). A crash (any exception that is not a
CTMapError) counts as wrong.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parent / "data"
HELSINKI_CRS = {"epsg": "EPSG:32635", "origin_utm_m": [385586.46494747966, 6671814.087540948],
                "window_size_m": [700.0, 600.0]}


def helsinki_reader_twin(merge: bool = True, areas: bool = True):
    """A twin carrying the landmarks of the default Helsinki twin (as built, 346 entries) and its CRS.

    ``areas``: with the named areas of its window (parks, squares, the railway yard:
    ``tests/data/helsinki_areas.json``, read from the bundled extract by :mod:`ctmap.twin.areas`, as a
    build adds them; tests/test_areas.py checks the file against a fresh read). False: without them,
    as a twin built before areas were read.

    ``merge``: merge the entries that are one place, as :meth:`Twin.load` does (False: the list as
    saved, as a reader before the merge saw it). Its radio map is empty: it is for reading queries only (landmark names, lat/lon), not routing.
    """
    from ctmap.twin.model import BaseStation, Landmark, Twin
    from ctmap.twin.places import merge_landmarks

    lms = [Landmark.from_dict(d) for d in json.loads((DATA / "helsinki_landmarks.json").read_text())]
    if merge:  # as Twin.load does (one place, one landmark)
        lms = merge_landmarks(lms)
    walk = np.ones((600, 700), bool)
    if merge and areas:
        from ctmap.twin.areas import with_areas

        lms = with_areas(lms, json.loads((DATA / "helsinki_areas.json").read_text()), walk, 1.0)
    pg = np.zeros((1, 600, 700), np.float32)
    bs = BaseStation("BS1", (350.0, 300.0, 25.0), power_dbm=40.0)
    return Twin(pg, walk, [bs], cell_size=1.0, frequency_hz=3.9e9, landmarks=lms,
                manifest={"name": "helsinki-landmarks", "crs": dict(HELSINKI_CRS)})


def read_request(twin, q: str) -> dict:
    """What the offline reader makes of ``q``, as a dict the mechanism tests compare: ``refused`` (the
    message) or the objective, threshold, detour, landmarks, via points, avoid names (one per area), start, end."""
    from ctmap.errors import CTMapError
    from ctmap.semantic.parser import parse_query

    try:
        r = parse_query(q, twin)
    except CTMapError as e:
        return {"refused": e.message}
    return {"objective": r.objective, "threshold": r.threshold_dbm, "detour": r.max_detour,
            "landmarks": dict(r.landmarks), "via": [tuple(v) for v in r.via],
            "avoid": list(dict.fromkeys(a["name"] for a in r.avoid)), "start": tuple(r.start), "end": tuple(r.end)}


def read_set(path) -> list[dict]:
    return [json.loads(line) for line in Path(path).read_text(encoding="utf-8").splitlines() if line.strip()]


def _norm(s: str) -> str:
    from ctmap.semantic.landmarks import normalize

    return normalize(s)


def find_landmark(twin, name: str):
    for lm in twin.landmarks:
        if lm.name == name:
            return lm
    n = _norm(name)
    hits = [lm for lm in twin.landmarks if n in [_norm(a) for a in lm.aliases]]
    if not hits:
        raise KeyError(f"no landmark named {name!r} in the twin")
    return hits[0]


def _place(twin, spec):
    """(point, landmark name or None, tolerance in metres) of an expected place."""
    if isinstance(spec, str):
        lm = find_landmark(twin, spec)
        return (float(lm.cell_m[0]), float(lm.cell_m[1])), lm.name, 1e-6
    if isinstance(spec, dict):
        x, y = (float(v) for v in twin.wgs84_to_local([spec["lon"], spec["lat"]]))
        return (x, y), None, 0.5
    return (float(spec[0]), float(spec[1])), None, 1e-6


def _same_point(p, q, tol) -> bool:
    return abs(float(p[0]) - q[0]) <= tol and abs(float(p[1]) - q[1]) <= tol


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(float(a), float(b), abs_tol=1e-9)


def compare(twin, case: dict, req) -> list[str]:
    """The fields of ``req`` that differ from ``case`` (empty when read right)."""
    bad = []
    for role in ("start", "end"):
        p, name, tol = _place(twin, case[role])
        got = req.start if role == "start" else req.end
        if not _same_point(got, p, tol) or req.landmarks.get(role) != name:
            bad.append("endpoint")
    if req.objective != case["objective"]:
        bad.append("objective")
    if not _close(req.threshold_dbm, case.get("threshold_dbm")) or not _close(req.max_detour, case.get("max_detour")):
        bad.append("constraint")
    via = list(getattr(req, "via", []) or [])
    want = [_place(twin, v) for v in case.get("via", [])]
    if len(via) != len(want) or not all(_same_point(g, p, tol) for g, (p, _, tol) in zip(via, want)):
        bad.append("via")
    # an area of several parts (a pedestrian street cut by a crossing) is one avoid entry per part, same name
    avoid = list(dict.fromkeys(a["name"] if isinstance(a, dict) else a.name for a in (getattr(req, "avoid", []) or [])))
    if avoid != [find_landmark(twin, n).name for n in case.get("avoid", [])]:
        bad.append("avoid")
    return sorted(set(bad))


def score(twin, cases: list[dict], parse=None) -> dict:
    """Outcome counts and, per case, (id, outcome, detail)."""
    from ctmap.errors import CTMapError
    from ctmap.semantic.parser import parse_query

    parse = parse or parse_query
    counts = {"right": 0, "wrong": 0, "refused": 0, "unclear": 0}
    rows = []
    for c in cases:
        try:
            req = parse(c["query"], twin)
        except CTMapError as e:
            if c.get("refuse"):
                ok = str(c["message_names"]).lower() in e.message.lower()
                outcome, detail = ("right" if ok else "unclear"), e.message
            else:
                outcome, detail = "refused", e.message
        except Exception as e:  # noqa: BLE001  (a crash is a wrong answer, reported)
            outcome, detail = "wrong", f"crash: {type(e).__name__}: {e}"
        else:
            if c.get("refuse"):
                outcome, detail = "wrong", "answered a malformed query"
            else:
                try:
                    bad = compare(twin, c, req)
                except KeyError as e:  # the set names a place this twin lacks: counted, not a crash of the harness
                    bad = [f"expected place unknown to the twin ({e})"]
                outcome, detail = ("wrong", ",".join(bad)) if bad else ("right", "")
        counts[outcome] += 1
        rows.append((c["id"], outcome, detail))
    return {"counts": counts, "n": len(cases), "rows": rows}


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score 95 % interval of a proportion k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))
