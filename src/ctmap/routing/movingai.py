"""Readers for the Moving AI grid benchmark formats (``.map`` and ``.map.scen``).

Sturtevant, "Benchmarks for Grid-Based Pathfinding", IEEE TCIAIG 4(2), 2012. A ``.map`` file has a
header (``type octile``, ``height H``, ``width W``, ``map``) and ``H`` rows of ``W`` characters;
``.``, ``G`` and ``S`` are passable, everything else (``@``, ``O``, ``T``, ``W``) is not. Row ``r`` of
the file becomes row ``iy = r`` of the grid, so a scenario's ``(x, y)`` is directly the cell
``(ix, iy)`` (the map appears mirrored north-south, which changes no length). Scenario optimal
lengths assume the octile rule with no corner cutting, i.e. this project's movement rule.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InvalidInput

PASSABLE = frozenset(".GS")


def read_map(path) -> np.ndarray:
    """Walkable mask ``[H, W]`` (bool) of a Moving AI ``.map`` file."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise InvalidInput(f"cannot read Moving AI map {p}: {e.strerror}") from None
    head, i = {}, 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            head[parts[0].lower()] = parts[1]
        i += 1
    try:
        h, w = int(head["height"]), int(head["width"])
    except (KeyError, ValueError):
        raise InvalidInput(f"{p} is not a Moving AI map: missing 'height'/'width' header") from None
    rows = [ln.rstrip("\r\n") for ln in lines[i + 1:i + 1 + h]]
    if len(rows) != h or any(len(r) < w for r in rows):
        raise InvalidInput(f"{p}: expected {h} rows of {w} characters after 'map'")
    return np.array([[ch in PASSABLE for ch in r[:w]] for r in rows], dtype=bool)


def read_scen(path) -> list[dict]:
    """Problems of a ``.map.scen`` file: dicts with ``bucket, map, width, height, start (x, y),
    goal (x, y), optimal`` (optimal octile length, cell units)."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise InvalidInput(f"cannot read Moving AI scenario {p}: {e.strerror}") from None
    out = []
    for ln in lines:
        parts = ln.split("\t") if "\t" in ln else ln.split()
        if len(parts) < 9 or parts[0].lower().startswith("version"):
            continue
        out.append({"bucket": int(parts[0]), "map": parts[1], "width": int(parts[2]), "height": int(parts[3]),
                    "start": (int(parts[4]), int(parts[5])), "goal": (int(parts[6]), int(parts[7])),
                    "optimal": float(parts[8])})
    return out
