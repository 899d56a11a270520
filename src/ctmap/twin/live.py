"""Live twin updates: one engine object, :class:`LiveTwin`, applies events and makes new versions.

A :class:`LiveTwin` holds the current :class:`~ctmap.twin.model.Twin` (:attr:`LiveTwin.twin`) and what
updating it needs: the Sionna scene with the current obstacles (loaded on the first re-trace, then
edited), the version log of versions not saved to disk, and the maps and routing grid of the version
before (for :meth:`LiveTwin.replan` and :meth:`ctmap.routing.Grid.inherit`). Every event is validated
once (:mod:`ctmap.twin.events` lists them), its new state is computed on a new Twin, and that Twin
becomes :attr:`LiveTwin.twin`: a Twin handed out earlier is never changed.

Every applied event makes a new version. ``DIR/versions/v<k>.json`` logs the event that created
version k (who, what, when, what was recomputed, timings) with the *previous* base stations and
obstacles, and ``DIR/versions/v<k>.npz`` holds only the arrays the event changed, as they were before
(a moved BS: one layer; an obstacle: the path gains and the packed mask; a power change: nothing).
:meth:`LiveTwin.rollback` walks these reverse deltas back and records the restore as a new version, so
the log stays linear and complete. Updates are atomic: the new state is computed on a new Twin, written
with the twin directory's atomic replace, and only then adopted; a failed or killed update leaves
the previous version intact. (:mod:`ctmap.twin.updates` keeps the older in-place functions.)
"""

from __future__ import annotations

import getpass
import json
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..errors import InvalidEvent
from ..jsonutil import json_default
from .events import base_walkable, obstacle_mask, prevalidate, timed_validation, validate_event
from .figures import write_figures
from .model import BaseStation, Twin
from .replan import replan as replan_routes
from .retrace import load_scene, obstacle_object, retrace_bs, rt_settings
from .sites import affected_by
from .stack import LayerStack
from .store import save_twin

_RESCALE = ("set_power", "disable_bs", "enable_bs")  # events that trace no ray


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def _who(ev: dict, who: str | None) -> str:
    if who:
        return who
    if ev.get("who"):
        return ev["who"]
    try:
        return f"{getpass.getuser()} (cli/api)"
    except Exception:
        return "unknown"


def _arrays(a) -> dict:
    if isinstance(a, dict):
        return a
    with np.load(a, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


class LiveTwin:
    """The live-update engine of one twin: ``LiveTwin(twin)`` or ``LiveTwin(directory)``.

    :meth:`apply` / :meth:`apply_events` / :meth:`rollback` return the same result dicts as
    :mod:`ctmap.twin.updates` always did and make a new :class:`Twin` the current one
    (:attr:`twin`); ``save=True`` writes each new version into the twin's directory atomically, a path
    writes there, ``None``/``False`` keeps it in memory (its reverse delta too, for rollback).
    """

    def __init__(self, twin: Twin | str | Path):
        self._twin = twin if isinstance(twin, Twin) else Twin.load(twin)
        self._scene = None  # the Sionna scene with the current obstacles, once loaded
        self._scene_dir: Path | None = None  # where the obstacles' meshes are written
        self._pending: list[tuple[dict, dict]] = []  # (record, reverse-delta arrays) not saved to disk
        self._previous: dict | None = None  # {"version", "rss_dbm", "walkable"} of the version before

    @property
    def twin(self) -> Twin:
        """The current version (a new Twin after every update; never edited)."""
        return self._twin

    @property
    def version(self) -> int:
        return self._twin.version

    @property
    def previous(self) -> dict | None:
        """The maps of the version before the current one: ``{"version", "rss_dbm", "walkable"}``, or None."""
        return self._previous

    def __repr__(self) -> str:
        return f"LiveTwin({self._twin!r})"

    # ----------------------------------------------------------------- scene
    def scene(self):
        """The twin's Sionna scene with its obstacles, loaded once and then kept (and edited) here."""
        if self._scene is None:
            self._scene, self._scene_dir = load_scene(self._twin)
        return self._scene

    def drop_scene(self) -> None:
        """Forget the cached scene (it is reloaded on the next re-trace)."""
        self._scene = None

    def _retrace(self, new: Twin, indices: list[int], walkable: np.ndarray) -> tuple[dict, dict]:
        t = time.perf_counter()
        cached = self._scene is not None
        sc = self.scene()
        load_s = 0.0 if cached else time.perf_counter() - t
        times, post_s = retrace_bs(self._twin, new, sc, indices, walkable)
        return times, {"post_process_s": post_s, "scene_load_s": load_s}

    # ----------------------------------------------------------------- applying
    def prevalidate(self, events: list) -> list[dict]:
        """Validate a batch against the states it will meet, computing nothing (:func:`ctmap.twin.events.prevalidate`)."""
        return prevalidate(self._twin, events)

    def apply(self, event: dict, *, who: str | None = None, save=None) -> dict:
        """Apply one event; return ``{version, event, recomputed, timings_s, coverage_fraction, walkable_fraction}``.

        On any error the current version (object and directory) stays as it was."""
        t0 = time.perf_counter()
        ev = validate_event(self._twin, event)
        return self._apply_valid(ev, who, save, t0, time.perf_counter() - t0)

    def apply_events(self, events: list, *, who: str | None = None, save=None) -> list[dict]:
        """Apply a batch of events in order, all or nothing.

        The whole batch is validated first (:meth:`prevalidate`), so a bad event anywhere changes nothing.
        Should a later step fail anyway (e.g. the ray tracer), the events already applied are undone by a
        rollback to the version before the batch (logged as such) and the error is raised.
        """
        if not isinstance(events, list) or not events:
            raise InvalidEvent("expected an event object or a non-empty list of events")
        checked = timed_validation(self._twin, events)
        start = self.version
        out = []
        try:
            for ev, validate_s in checked:
                out.append(self._apply_valid(ev, who, save, time.perf_counter() - validate_s, validate_s))
        except BaseException:
            if self.version > start:
                self.rollback(start, who="(failed batch)", save=save)
            raise
        return out

    def _apply_valid(self, ev: dict, who, save, t0: float, validate_s: float) -> dict:
        try:
            new, before, rec, timings = self._compute(ev)
            timings["validate_s"] = validate_s
            t = time.perf_counter()
            _ = new.rss_dbm, new.serving_bs  # derive the signal layers now so the timing includes them
            timings["derive_s"] = time.perf_counter() - t
            record = self._record(ev, _who(ev, who), rec, timings, sorted(before))
            self._commit(new, record, before, save)
        except BaseException:
            if ev["type"] in ("add_obstacle", "remove_obstacle"):
                self.drop_scene()  # the cached scene may hold the edit; the twin does not
            raise
        timings["total_s"] = time.perf_counter() - t0
        return {"version": record["version"], "event": ev, "recomputed": rec, "timings_s": timings,
                "coverage_fraction": new.coverage_fraction, "walkable_fraction": new.walkable_fraction}

    def _compute(self, ev: dict) -> tuple[Twin, dict, dict, dict]:
        """New state for a validated event: (new twin, reverse-delta arrays, recomputed record, timings)."""
        twin, kind = self._twin, ev["type"]
        new = twin.copy(share_arrays=kind in _RESCALE)  # arrays an event rewrites are copied first
        before: dict[str, np.ndarray] = {}
        timings: dict = {}
        if kind in _RESCALE:
            bs = new.base_stations[new.bs_index(ev["bs"])]
            if kind == "set_power":
                bs.power_dbm = ev["power_dbm"]
            else:
                bs.enabled = kind == "enable_bs"
            rec = {"traced_bs": [], "rescaled": [bs.name], "mask": False, "what": "rescaled stored path gain (no ray tracing)"}
        elif kind == "move_bs":
            i = new.bs_index(ev["bs"])
            bs = new.base_stations[i]
            old_pos = np.array(bs.position_m)
            bs.position_m = tuple(ev["position_m"])
            if "look_at_m" in ev:
                bs.look_at_m, bs.orientation_deg = tuple(ev["look_at_m"]), None
            elif "orientation_deg" in ev:
                bs.orientation_deg, bs.look_at_m = tuple(ev["orientation_deg"]), None
            elif bs.look_at_m is not None:  # keep the pointing direction: shift the look-at point along
                bs.look_at_m = tuple(float(v) for v in np.array(bs.look_at_m) + (np.array(bs.position_m) - old_pos))
            before[f"path_gain_{i}"] = twin.path_gain[i].copy()
            if "ray_hit" in twin.extra_arrays:
                before[f"ray_hit_{i}"] = twin.extra_arrays["ray_hit"][i].copy()
            tr, pp = self._retrace(new, [i], new.walkable)
            timings.update({"trace_s": sum(tr.values()), "trace_per_bs_s": tr, **pp})
            rec = {"traced_bs": [bs.name], "rescaled": [], "mask": False, "what": f"re-traced {bs.name} only"}
        else:
            obs = list(new.manifest.get("obstacles", []))
            if kind == "add_obstacle":
                ob = {k: ev[k] for k in ("name", "polygon_m", "height_m", "material", "z0_m")}
                obs.append(ob)
            else:
                obs = [o for o in obs if o["name"] != ev["name"]]
            new.manifest["obstacles"] = obs
            t = time.perf_counter()
            walk = base_walkable(twin) & ~obstacle_mask(twin, obs)
            timings["mask_s"] = time.perf_counter() - t
            before["path_gain"] = twin.path_gain.copy()
            before["walkable"] = np.packbits(twin.walkable)
            if "ray_hit" in twin.extra_arrays:
                before["ray_hit"] = np.packbits(twin.extra_arrays["ray_hit"])
            t = time.perf_counter()
            sc = self.scene()
            if kind == "add_obstacle":
                sc.edit(add=[obstacle_object(ob, self._scene_dir)])
            else:
                sc.edit(remove=[f"obs-{ev['name']}"])
            timings["scene_edit_s"] = time.perf_counter() - t
            new.walkable = walk
            poly = ob["polygon_m"] if kind == "add_obstacle" else next(
                o["polygon_m"] for o in twin.manifest.get("obstacles", []) if o["name"] == ev["name"])
            reach = (max(rt_settings(twin).smoothing_radii, default=0) + 1) * twin.cell_size
            idx = affected_by(new.base_stations, poly, margin_m=reach)  # all, unless BS are windowed (sites)
            try:
                tr, pp = self._retrace(new, idx, walk)
            except BaseException:
                self.drop_scene()  # the cached scene no longer matches the twin: reload on next use
                raise
            timings.update({"trace_s": sum(tr.values()), "trace_per_bs_s": tr, **pp})
            changed = int((walk != twin.walkable).sum())
            rec = {"traced_bs": [new.base_stations[i].name for i in idx], "rescaled": [], "mask": True,
                   "mask_cells_changed": changed, "what": "scene edited, all BS re-traced, walkable mask updated"
                   if len(idx) == new.n_bs else f"scene edited, the {len(idx)} BS whose trace window meets the "
                   f"obstacle re-traced ({new.n_bs - len(idx)} kept), walkable mask updated"}
        new.invalidate()
        return new, before, rec, timings

    def _record(self, ev: dict, who: str, rec: dict, timings: dict, arrays: list[str]) -> dict:
        twin = self._twin
        return {"version": twin.version + 1, "parent": twin.version, "time": _now(), "who": who, "event": ev,
                "recomputed": rec, "timings_s": timings, "delta_arrays": arrays,
                "previous": {"base_stations": [b.to_dict() for b in twin.base_stations],
                             "obstacles": list(twin.manifest.get("obstacles", []))}}

    def _commit(self, new: Twin, record: dict, before: dict, save) -> None:
        """Write the new version (atomically when saving), then make it the current one."""
        old = self._twin
        new.manifest["version"] = record["version"]
        events = list(new.manifest.get("events", []))
        events.append({k: record[k] for k in ("version", "time", "who", "event")})
        new.manifest["events"] = events
        t = time.perf_counter()
        if save:
            target = old.path if save is True else Path(save)
            if target is None:
                raise InvalidEvent("this twin has no directory to save the update into; pass save=DIR")

            def extra(tmp: Path):
                vd = tmp / "versions"
                vd.mkdir(exist_ok=True)
                if before:
                    np.savez_compressed(vd / f"v{record['version']}.npz", **before)
                (vd / f"v{record['version']}.json").write_text(json.dumps(record, indent=1, default=json_default))

            save_twin(new, target, extra_files=extra)
            record["timings_s"]["save_s"] = time.perf_counter() - t
        else:
            self._pending.append((record, before))
        # the maps of the version before are remembered so that replan() can prove which routes stay
        # optimal, and its routing grid so that the new version's grid can inherit what stays exact
        self._previous = {"version": old.version, "rss_dbm": old.rss_dbm, "walkable": old.walkable}
        new.remember_grid(old.cached_grid())
        self._twin = new

    # ----------------------------------------------------------------- versions and rollback
    def _records(self) -> dict[int, tuple[dict, dict]]:
        """Version records with their reverse-delta arrays: {version: (record, arrays)}."""
        out: dict[int, tuple[dict, dict]] = {}
        path = self._twin.path
        if path is not None and (Path(path) / "versions").is_dir():
            vd = Path(path) / "versions"
            for f in vd.glob("v*.json"):
                rec = json.loads(f.read_text())
                npz = vd / f"v{rec['version']}.npz"
                out[rec["version"]] = (rec, npz if npz.is_file() else {})
        for rec, before in self._pending:
            out[rec["version"]] = (rec, before)
        return out

    def versions(self) -> list[dict]:
        """Every version of the twin: the build (1) and one row per applied event, oldest first."""
        rows = [{"version": 1, "time": self._twin.manifest.get("built_at", ""), "who": "build", "event": None}]
        for v, (rec, _) in sorted(self._records().items()):
            rows.append({k: rec.get(k) for k in ("version", "parent", "time", "who", "event", "recomputed")})
        return rows

    def state_at(self, version: int) -> Twin:
        """A copy of the twin as it was at ``version`` (walking the reverse deltas back)."""
        twin = self._twin
        if not (1 <= version <= twin.version):
            raise InvalidEvent(f"version {version} does not exist (this twin has versions 1..{twin.version})")
        recs = self._records()
        t = twin.copy()
        for v in range(twin.version, version, -1):
            if v not in recs:
                raise InvalidEvent(f"the log of version {v} is missing; cannot roll back past it")
            rec, arr = recs[v]
            for k, val in _arrays(arr).items():
                if k == "path_gain":
                    t.path_gain = LayerStack.from_dense(val)
                elif k.startswith("path_gain_"):
                    t.path_gain[int(k.rsplit("_", 1)[1])] = val
                elif k == "walkable":
                    t.walkable = np.unpackbits(val, count=t.walkable.size).reshape(t.walkable.shape).astype(bool)
                elif k == "ray_hit":
                    hit = t.extra_arrays["ray_hit"]
                    t.extra_arrays["ray_hit"] = np.unpackbits(val, count=hit.size).reshape(hit.shape).astype(bool)
                elif k.startswith("ray_hit_"):
                    t.extra_arrays["ray_hit"][int(k.rsplit("_", 1)[1])] = val
            t.base_stations = [BaseStation.from_dict(d) for d in rec["previous"]["base_stations"]]
            t.manifest["obstacles"] = list(rec["previous"]["obstacles"])
        t.invalidate()
        return t

    def rollback(self, version: int, *, who: str | None = None, save=None) -> dict:
        """Restore the maps, base stations and obstacles of ``version`` exactly, as a new version."""
        t0 = time.perf_counter()
        twin = self._twin
        old = self.state_at(version)
        changed = {}
        if not old.path_gain.equal(twin.path_gain):
            changed["path_gain"] = twin.path_gain.copy()
        if not np.array_equal(old.walkable, twin.walkable):
            changed["walkable"] = np.packbits(twin.walkable)
        if "ray_hit" in twin.extra_arrays and not np.array_equal(old.extra_arrays["ray_hit"], twin.extra_arrays["ray_hit"]):
            changed["ray_hit"] = np.packbits(twin.extra_arrays["ray_hit"])
        new = twin.copy()
        new.path_gain, new.walkable = old.path_gain, old.walkable
        new.extra_arrays = old.extra_arrays
        new.base_stations = old.base_stations
        new.manifest["obstacles"] = list(old.manifest.get("obstacles", []))
        new.invalidate()
        ev = {"type": "rollback", "to_version": int(version)}
        rec = {"traced_bs": [], "rescaled": [], "mask": "walkable" in changed, "what": f"restored version {version}"}
        timings = {"restore_s": time.perf_counter() - t0}
        record = self._record(ev, _who(ev, who), rec, timings, sorted(changed))
        scene_changed = old.manifest.get("obstacles", []) != twin.manifest.get("obstacles", [])
        self._commit(new, record, changed, save)
        if scene_changed:
            self.drop_scene()
        timings["total_s"] = time.perf_counter() - t0
        return {"version": record["version"], "event": ev, "recomputed": rec, "timings_s": timings}

    def _adopt_into(self, twin: Twin) -> None:
        """Make ``twin`` (the object this engine started from) the current version in place: its state
        becomes the current Twin's, and later updates start from it (:mod:`ctmap.twin.updates`)."""
        if self._twin is not twin:
            twin.__dict__.update(self._twin.__dict__)
            self._twin = twin

    # ----------------------------------------------------------------- after an update
    def replan(self, routes: list, *, threads: int | None = None) -> dict:
        """Re-plan active routes on the current version (:func:`ctmap.twin.replan.replan`), keeping
        those that the last update provably left optimal."""
        return replan_routes(self._twin, routes, threads=threads, previous=self._previous)

    def refresh_figures(self) -> None:
        """Redraw the figures of the saved current version (atomic directory replace)."""
        twin = self._twin
        if twin.path is None:
            return
        save_twin(twin, twin.path, extra_files=lambda tmp: write_figures(twin, Path(tmp) / "figures"))
