"""Prepared routing tables on disk: computed once per twin, loaded by every later process.

:meth:`Grid.prepare` builds ALT landmark tables and the ``widest`` bottleneck tree (about 2.5 s on
the default 700 x 600 twin); with them an inverse-signal query takes a few milliseconds instead of
tens. :func:`load_or_prepare` makes that the default path of every entry point: it looks for a table
file beside the twin, loads it when it was computed on exactly this grid's costs, and otherwise
prepares the grid and writes the file (atomically) for the next process.

A file is valid for one grid only: its name and its content carry :func:`fingerprint`, a hash of
everything the prepared objectives' costs depend on (mask, best-server RSS, the no-coverage floor,
the cell size and this module's format). Loaded tables are therefore the tables :meth:`Grid.prepare`
would compute with the same landmark count and seed, and routes stay exact; a twin whose arrays
changed (a rebuild, a saved live update) gets a new fingerprint and prepares again. Size on disk:
4 bytes per cell and landmark for each landmark objective, plus 8 bytes per cell for the tree (about
30 MB for the default twin). ``CTMAP_TABLES=off`` turns the whole mechanism off (prepare explicitly).
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import time
from pathlib import Path

import numpy as np

from ..fileio import write_atomic
from . import prepare as P
from .objectives import OBJECTIVE_TABLE

log = logging.getLogger(__name__)

#: What :func:`load_or_prepare` prepares by default: the landmark tables of the two objectives most
#: queries use, and the ``widest`` bottleneck tree (``balanced`` takes longer and is prepared on request).
DEFAULT_PREPARED = ("inverse-signal", "shortest", "widest")
FORMAT = 1
DIRNAME = "routing"
_LM_FIELDS = ("lm", "delta", "sym", "lm_to", "delta_to", "lam0")
_TREE = ("leaf_parent", "node_parent", "node_weight")


def enabled() -> bool:
    """Whether prepared tables are loaded and stored automatically (``CTMAP_TABLES``, on by default)."""
    return os.environ.get("CTMAP_TABLES", "on").strip().lower() not in ("0", "off", "no", "false")


def fingerprint(grid) -> str:
    """Hex digest of what prepared tables depend on: shape, cell size, mask, RSS and its floor."""
    h = hashlib.blake2b(digest_size=16)
    h.update(f"ctmap-tables/{FORMAT}/{grid.ny}x{grid.nx}/{grid.cell_size!r}/{grid.floor_dbm!r}".encode())
    h.update(np.ascontiguousarray(grid.walkable).tobytes())
    h.update(b"rss:" + (b"none" if grid.rss_dbm is None else np.ascontiguousarray(grid.rss_dbm).tobytes()))
    return h.hexdigest()


def table_path(directory, grid) -> Path:
    """The table file of ``grid`` in the twin directory ``directory``."""
    return Path(directory) / DIRNAME / f"tables-{fingerprint(grid)[:20]}.npz"


def save_tables(grid, path) -> tuple[str, ...]:
    """Write the tables prepared on ``grid`` itself (inherited ones are left out) to ``path``
    atomically; returns what was written."""
    arrays: dict[str, np.ndarray] = {"fingerprint": np.array(fingerprint(grid))}
    names = []
    with grid._alt.lock:
        for obj, alt in grid._alt.items():
            if P.own(grid, alt):
                for field in _LM_FIELDS:
                    arrays[f"{obj}/{field}"] = np.asarray(getattr(alt, field))
                names.append(obj)
    tree = grid._cache.get("bottleneck_tree")
    if tree is not None:
        for field, arr in zip(_TREE, tree):
            arrays[f"widest/{field}"] = arr
        names.append("widest")
    arrays["objectives"] = np.array(names)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_atomic(path, buf.getvalue())
    return tuple(names)


def load_tables(grid, path) -> tuple[str, ...]:
    """Install the tables of ``path`` on ``grid`` when they were computed on this grid's costs;
    returns the objectives installed (empty for a missing, foreign or unreadable file)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["fingerprint"]) != fingerprint(grid):
                return ()
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError, EOFError) as exc:
        log.info("ignoring routing tables %s: %s", path, exc)
        return ()
    names = [str(n) for n in data["objectives"]]
    with grid._alt.lock:
        for obj in names:
            if obj == "widest":
                grid._cache["bottleneck_tree"] = tuple(data[f"widest/{f}"] for f in _TREE)
                continue
            v = {f: data[f"{obj}/{f}"] for f in _LM_FIELDS}
            entry = OBJECTIVE_TABLE[obj]
            if obj == "shortest":
                grid._short_routes = {}  # as prepare() does: new tables may break ties differently
            grid._alt[obj] = P.Landmarks(v["lm"], v["delta"], int(v["sym"]), v["lm_to"], v["delta_to"],
                                         float(v["lam0"]), grid._walk, entry.table_base(grid, float(v["lam0"])))
    return tuple(names)


def load_or_prepare(grid, directory, objectives=DEFAULT_PREPARED) -> dict:
    """Give ``grid`` (the grid of the twin in ``directory``) its prepared tables: loaded from the
    table file when there is one for exactly these costs, else prepared and stored there (a directory
    that cannot be written keeps them in memory only). Returns ``{"tables": "loaded"|"prepared"|"off",
    "seconds": ..., "path": ...}``."""
    if not enabled():
        return {"tables": "off", "seconds": 0.0, "path": None}
    t0 = time.perf_counter()
    path = table_path(directory, grid)
    wanted = [o for o in objectives if o == "shortest" or grid.rss_dbm is not None]
    have = load_tables(grid, path) if path.is_file() else ()
    missing = [o for o in wanted if o not in have]
    if not missing:
        return {"tables": "loaded", "seconds": time.perf_counter() - t0, "path": str(path)}
    grid.prepare(missing)
    try:
        save_tables(grid, path)
        for old in path.parent.glob("tables-*.npz"):
            if old != path:
                old.unlink(missing_ok=True)
    except OSError as exc:  # a read-only twin: the tables serve this process only
        log.info("could not store routing tables in %s: %s", path.parent, exc)
    return {"tables": "prepared", "seconds": time.perf_counter() - t0, "path": str(path)}
