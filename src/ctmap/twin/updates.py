"""Compatibility (kept for one release): the in-place live-update functions, over :class:`LiveTwin`.

New code uses :class:`ctmap.twin.live.LiveTwin`, whose updates return new Twin values. Here, as
before, ``apply_event(twin, ev)``, ``twin.apply(ev)``, ``twin.rollback(v)`` and ``twin.versions()``
change ``twin`` itself: each twin object gets one LiveTwin on first use (kept on the object, so later
calls share its Sionna scene, in-memory version log and previous maps for :func:`replan`), and each
new version's state is copied back into the object. Names of :mod:`ctmap.twin.events`,
:mod:`ctmap.twin.replan` and :mod:`ctmap.twin.retrace` stay importable here.
"""

from __future__ import annotations

from .events import EVENT_TYPES, MAX_OBSTACLE_HEIGHT_M, POWER_RANGE_DBM, base_walkable  # noqa: F401
from .events import obstacle_height, obstacle_mask, obstacle_polygon, prevalidate, validate_event  # noqa: F401
from .live import LiveTwin
from .model import Twin
from .replan import SKIPPABLE, replan as _replan  # noqa: F401
from .retrace import rt_settings, scene_xml_path  # noqa: F401


def live_of(twin: Twin) -> LiveTwin:
    """The LiveTwin of ``twin`` used by the functions here (made on first use; ``twin.copy()`` has none)."""
    live = twin.__dict__.get("_live")
    if live is None:
        live = twin._live = LiveTwin(twin)
    return live


def _in_place(twin: Twin, op):
    live = live_of(twin)
    try:
        return op(live)
    finally:
        live._adopt_into(twin)  # also after a failed batch's rollback


def apply_event(twin: Twin, event: dict, *, who: str | None = None, save=None) -> dict:
    """Apply one event to ``twin`` in place (:meth:`LiveTwin.apply`); on any error nothing changes."""
    return _in_place(twin, lambda live: live.apply(event, who=who, save=save))


def apply_events(twin: Twin, events: list, *, who: str | None = None, save=None) -> list[dict]:
    """Apply a batch to ``twin`` in place, all or nothing (:meth:`LiveTwin.apply_events`)."""
    return _in_place(twin, lambda live: live.apply_events(events, who=who, save=save))


def rollback(twin: Twin, version: int, *, who: str | None = None, save=None) -> dict:
    """Restore ``version`` in ``twin`` exactly, as a new version (:meth:`LiveTwin.rollback`)."""
    return _in_place(twin, lambda live: live.rollback(version, who=who, save=save))


def list_versions(twin: Twin) -> list[dict]:
    """The version log of ``twin`` (:meth:`LiveTwin.versions`)."""
    return live_of(twin).versions()


def state_at(twin: Twin, version: int) -> Twin:
    """A copy of ``twin`` as it was at ``version`` (:meth:`LiveTwin.state_at`)."""
    return live_of(twin).state_at(version)


def replan(twin: Twin, routes: list, *, threads: int | None = None) -> dict:
    """Re-plan ``routes`` on ``twin`` (:func:`ctmap.twin.replan.replan`), knowing its last in-place update."""
    return _replan(twin, routes, threads=threads, previous=getattr(twin.__dict__.get("_live"), "previous", None))


def refresh_figures(twin: Twin) -> None:
    """Redraw the figures of a saved twin for its current version (:meth:`LiveTwin.refresh_figures`)."""
    live_of(twin).refresh_figures()


def rt_scene(twin: Twin):
    """The twin's Sionna scene with its obstacles, loaded once and kept (:meth:`LiveTwin.scene`)."""
    return live_of(twin).scene()


def drop_scene(twin: Twin) -> None:
    """Forget the cached scene of ``twin`` (:meth:`LiveTwin.drop_scene`)."""
    live_of(twin).drop_scene()


def _apply(self: Twin, event: dict, *, who: str | None = None, save=None) -> dict:
    """Apply a live-update event in place; returns the result record (``save=True``: write the new
    version into the twin directory atomically). Kept for one release: prefer ``LiveTwin(twin).apply``."""
    return apply_event(self, event, who=who, save=save)


def _rollback(self: Twin, version: int, *, save=None) -> dict:
    """Restore an earlier version's maps exactly (recorded as a new version), in place (prefer LiveTwin)."""
    return rollback(self, version, save=save)


def _versions(self: Twin) -> list[dict]:
    """The version log: the build and every applied event (who, what, when) (prefer LiveTwin.versions)."""
    return list_versions(self)


Twin.apply, Twin.rollback, Twin.versions = _apply, _rollback, _versions
