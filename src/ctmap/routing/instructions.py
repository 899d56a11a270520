"""Turn-by-turn instructions of a network route, with the signal on every step.

A step is a maximal run of the route's parts along ways of the same label: the street's ``name``,
or, for unnamed ways, their kind (``footway``, ``sidewalk``, ``crossing``, ``steps``, ...). The turn
into a step comes from the change of compass bearing between the last metre-scale segment before it
and the first one of the step (positive = clockwise = right):

==============  ==========================
``|change|``    turn
==============  ==========================
< 20 deg        ``straight``
20 - 45 deg     ``slight left`` / ``slight right``
45 - 135 deg    ``left`` / ``right``
135 - 170 deg   ``sharp left`` / ``sharp right``
>= 170 deg      ``u-turn``
==============  ==========================

The first step's turn is ``depart``; a last instruction ``arrive`` (0 m) ends the list, so the steps'
``distance_m`` add up to the route's length. Each step carries its length-weighted mean and its
minimum RSS (dBm) and, when part of it is below the threshold, a warning in its text ("weak signal
for 40 m on Mikonkatu").
"""

from __future__ import annotations

import math

import numpy as np

TURNS = ((20.0, "straight"), (45.0, "slight"), (135.0, ""), (170.0, "sharp"))
COMPASS = ("north", "north-east", "east", "south-east", "south", "south-west", "west", "north-west")
#: How an unnamed way's kind reads in a sentence ("along the pedestrian street").
KIND_WORDS = {"pedestrian": "pedestrian street", "service": "service road", "residential": "residential street",
              "living_street": "living street", "unclassified": "road", "tertiary": "road", "secondary": "road",
              "primary": "road", "track": "track", "trail": "trail", "corridor": "corridor", "path": "path",
              "elevator": "elevator", "cycleway": "cycleway"}
#: Below this many metres a dip under the threshold is not worth a warning.
WARN_MIN_M = 1.0


def bearing(dx: float, dy: float) -> float:
    """Compass bearing of a direction in the local frame (x east, y north), degrees clockwise from north."""
    return math.degrees(math.atan2(dx, dy)) % 360.0


def turn_of(before: float, after: float) -> str:
    """The turn word for a change of bearing from ``before`` to ``after`` (degrees)."""
    change = (after - before + 540.0) % 360.0 - 180.0
    mag = abs(change)
    side = "right" if change > 0 else "left"
    for limit, word in TURNS:
        if mag < limit:
            if word == "straight":
                return word
            return f"{word} {side}".strip()
    return "u-turn"


def _label(network, edge: int) -> tuple[str, str]:
    name = network.names[edge] or ""
    kind = network.kinds[edge] or "way"
    return (name or KIND_WORDS.get(kind, kind)), ("street" if name else kind)


def _direction(network, part) -> tuple[float, float]:
    e, a, b = part
    p, q = network.xy[network.edges[e, 0]], network.xy[network.edges[e, 1]]
    d = (q - p) * (1.0 if b >= a else -1.0)
    return float(d[0]), float(d[1])


def _phrase(turn: str, label: str, kind: str) -> str:
    on = f"on {label}" if kind == "street" else f"along the {label}"
    if turn == "depart":
        return on
    if turn == "straight":
        return f"Continue straight {on}"
    if turn == "u-turn":
        return f"Make a U-turn {on}"
    return f"Turn {turn} {'onto ' + label if kind == 'street' else 'along the ' + label}"


def instructions(network, parts, sample_part, sample_cells, sample_len, rss_dbm, *, threshold_dbm=-100.0) -> list:
    """The instruction list ``[{text, street, turn, distance_m, mean_rss_dbm, min_rss_dbm}, ...]``.

    ``parts`` are the route's ``(edge, t_from, t_to)``; ``sample_*`` the samples of
    :meth:`ctmap.routing.network.Network.part_pieces` (part index, cell, metres); ``rss_dbm`` the
    grid's signal layer (``None``: no signal figures).
    """
    walked = [(i, p) for i, p in enumerate(parts) if p[1] != p[2]]
    if not walked:
        return [{"text": "You are at your destination", "street": "", "turn": "arrive", "distance_m": 0.0,
                 "mean_rss_dbm": None, "min_rss_dbm": None}]
    groups: list[list] = []
    for i, p in walked:
        lab = _label(network, p[0])
        if groups and groups[-1][0] == lab:
            groups[-1][1].append(i)
        else:
            groups.append([lab, [i]])
    s_all = None if rss_dbm is None else rss_dbm[sample_cells[:, 0], sample_cells[:, 1]].astype(np.float64)
    out = []
    prev_dir = None
    for (label, kind), idx in groups:
        sel = np.isin(sample_part, idx)
        dist = float(sample_len[sel].sum())
        d0 = _direction(network, parts[idx[0]])
        turn = "depart" if prev_dir is None else turn_of(bearing(*prev_dir), bearing(*d0))
        prev_dir = _direction(network, parts[idx[-1]])
        mean = mn = None
        text = _phrase(turn, label, kind)
        if turn == "depart":
            text = f"Head {COMPASS[int(((bearing(*d0) + 22.5) % 360) // 45)]} {text}"
        text += f" for {dist:.0f} m"
        if s_all is not None and sel.any():
            s, w = s_all[sel], sample_len[sel]
            mean = float((s * w).sum() / max(w.sum(), 1e-12))
            mn = float(s.min())
            weak = float(w[s < threshold_dbm].sum())
            if weak >= WARN_MIN_M:
                where = f"on {label}" if kind == "street" else f"along the {label}"
                text += f" (weak signal for {weak:.0f} m {where}, below {threshold_dbm:g} dBm)"
        out.append({"text": text, "street": label, "turn": turn,
                    "distance_m": dist, "mean_rss_dbm": mean, "min_rss_dbm": mn})
    out.append({"text": "Arrive at your destination", "street": "", "turn": "arrive", "distance_m": 0.0,
                "mean_rss_dbm": None, "min_rss_dbm": None})
    return out
