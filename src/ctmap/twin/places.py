"""One place, one landmark: merging the entries of a landmark list that name the same place.

OpenStreetMap often holds a place twice: a building and a node inside it (the central railway
station is both a ``building`` with its name and a ``railway=station`` node carrying that name among
its aliases). Two entries are **the same place** when they share a name (a name or an alias, compared
case-, accent- and space-insensitively; generic kind phrases such as "the station" do not count)
and their representative points lie within :data:`MERGE_RADIUS_M` of each other, or one's point
lies inside the other's footprint (when footprints are given). Same places are merged into the
first entry of the group (named buildings come first in a build): its name, kind, position and
walkable cell, with every other name and alias of the group kept as aliases (and the first outline
of an area in the group, ``area_m``, when the first entry has none). A name is then
ambiguous only when two different places carry it (two cafés of a chain far apart stay two).

:func:`merge_landmarks` is applied when a twin is built and when a twin's landmarks are loaded,
so twins built before it benefit too. It works on any objects with ``name``, ``position_m`` and
``aliases`` (:class:`ctmap.twin.model.Landmark`) and returns new objects (``dataclasses.replace``).
"""

from __future__ import annotations

import math
import re
import unicodedata
from dataclasses import replace

from shapely.geometry import Point

#: two entries sharing a name are one place when their points are at most this far apart (metres);
#: a station node and the station building's representative point are ~60 m apart in Helsinki,
#: while two branches of a chain sharing a name are hundreds of metres apart (the closest pair of
#: distinct same-name places in the default Helsinki twin is 136 m apart)
MERGE_RADIUS_M = 75.0

#: generic phrases added for a kind (never evidence that two entries are one place)
GENERIC_ALIASES = {"the station", "the railway station", "the train station", "central station", "the bus station",
                   "the museum", "the cathedral", "the church", "the university", "the library", "the theatre",
                   "the theater", "the hotel", "the post office", "the bank", "the parliament",
                   "the government building"}


def _key(s: str) -> str:
    t = unicodedata.normalize("NFKD", str(s))
    t = "".join(c for c in t if not unicodedata.combining(c)).lower()
    return re.sub(r"[^a-z0-9]+", " ", t).strip()


def _names(lm) -> set[str]:
    return {_key(n) for n in [lm.name, *lm.aliases] if n and n.lower() not in GENERIC_ALIASES} - {""}


def merge_landmarks(landmarks, *, radius_m: float = MERGE_RADIUS_M, footprints=None) -> list:
    """``landmarks`` with every group of entries that are the same place merged into its first entry.

    ``footprints``: optional list (one per landmark, ``None`` allowed) of shapely polygons; an entry
    whose point lies inside another's footprint and shares a name with it is the same place at any
    distance. The order of the remaining entries is kept.
    """
    lms = list(landmarks)
    n = len(lms)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    names = [_names(lm) for lm in lms]
    by_name: dict[str, list[int]] = {}
    for i, ns in enumerate(names):
        for k in ns:
            by_name.setdefault(k, []).append(i)
    for idx in by_name.values():
        for a in range(len(idx)):
            for b in range(a + 1, len(idx)):
                i, j = idx[a], idx[b]
                if find(i) == find(j):
                    continue
                (xi, yi), (xj, yj) = lms[i].position_m[:2], lms[j].position_m[:2]
                same = math.hypot(xi - xj, yi - yj) <= radius_m
                if not same and footprints is not None:
                    fi, fj = footprints[i], footprints[j]
                    same = (fi is not None and fi.covers(Point(xj, yj))) or (fj is not None and fj.covers(Point(xi, yi)))
                if same:
                    ri, rj = find(i), find(j)
                    parent[max(ri, rj)] = min(ri, rj)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    if all(len(g) == 1 for g in groups.values()):
        return lms
    out = []
    for i in range(n):
        g = groups.get(i)
        if g is None:
            continue
        head = lms[g[0]]
        aliases = list(head.aliases)
        for j in g[1:]:
            aliases += [lms[j].name, *lms[j].aliases]
        seen, keep = {_key(head.name)}, []
        for a in aliases:
            k = _key(a) if a.lower() not in GENERIC_ALIASES else a.lower()
            if k and k not in seen:
                seen.add(k)
                keep.append(a)
        area = getattr(head, "area_m", None) or next((lms[j].area_m for j in g[1:] if getattr(lms[j], "area_m", None)), None)
        out.append(replace(head, aliases=keep, area_m=area) if area is not None else replace(head, aliases=keep))
    return out
