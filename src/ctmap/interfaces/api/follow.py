"""Live updates across worker processes: every worker follows the twin directory's version log.

With ``ctmap serve DIR --workers N`` each worker holds its own copy of the twin. A write (events,
rollback) is taken by whichever worker receives it: under an exclusive :func:`ctmap.twin.store.twin_lock`
that worker first catches up with the directory (:func:`catch_up`), applies the update through its
:class:`~ctmap.twin.live.LiveTwin` and saves the new version into ``DIR`` atomically, with its record in
``DIR/versions/`` (the shared version log), and serves it at once. Every worker polls ``DIR/twin.json``
every :data:`FOLLOW_INTERVAL_S` seconds (:class:`Follower`, under a shared lock, so never between a
writer's two renames) and, when the directory holds a newer version, loads and prepares it and swaps
it in with one reference assignment. So an update accepted by one worker is served by every worker
within ``FOLLOW_INTERVAL_S`` plus the time to load and prepare the new version (:data:`FOLLOW_DELAY_S`
documents the bound the tests use); each request reads one snapshot from its start to its answer
(:mod:`ctmap.interfaces.api.state`), so none sees a half-applied twin or mixes two versions.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from ...errors import CTMapError
from ...twin.live import LiveTwin
from ...twin.model import Twin
from ...twin.store import read_manifest, twin_lock

log = logging.getLogger("ctmap.api")

FOLLOW_INTERVAL_S = 0.5  # how often a worker looks for a newer version in the twin directory
FOLLOW_DELAY_S = 5.0  # documented bound: poll interval + load and prepare (about 1 s on the default twin)


def disk_version(directory: Path, *, locked: bool = False) -> int:
    """The version saved in ``directory`` (read under a shared lock unless the caller holds one)."""
    if locked:
        return int(read_manifest(directory).get("version", 1))
    with twin_lock(directory, exclusive=False):
        return int(read_manifest(directory).get("version", 1))


def catch_up(state, *, locked: bool = False) -> bool:
    """Serve the version saved in the shared directory when it is newer than this worker's (call with
    ``state.update_lock`` held; ``locked``: the caller holds the directory's lock too). True if swapped."""
    directory = state.shared_dir
    if disk_version(directory, locked=locked) <= state.live.version:
        return False
    if locked:
        twin = Twin.load(directory)
    else:
        with twin_lock(directory, exclusive=False):
            twin = Twin.load(directory)
    state.live = LiveTwin(twin.copy())
    snap = state.publish(twin, copy=False, render_first=False)
    state.prepare_in_background(snap)
    return True


class Follower(threading.Thread):
    """A daemon thread that calls :func:`catch_up` every ``interval`` seconds until :meth:`stop`."""

    def __init__(self, state, interval: float = FOLLOW_INTERVAL_S):
        super().__init__(name="ctmap-follow", daemon=True)
        self.state, self.interval = state, interval
        self._stop = threading.Event()

    def run(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                if disk_version(self.state.shared_dir) > self.state.live.version:
                    with self.state.update_lock:
                        catch_up(self.state)
            except (CTMapError, OSError) as e:  # e.g. the directory was removed: keep serving what we have
                log.warning("following %s: %s", self.state.shared_dir, e)
            except Exception:  # a bug: log it, keep serving
                log.exception("following %s", self.state.shared_dir)

    def stop(self) -> None:
        self._stop.set()
