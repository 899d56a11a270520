"""Live updates in the background with progress a person can follow: a job per update.

Owns :class:`Jobs` (one per :class:`ServerState`, :func:`jobs_of`): :meth:`Jobs.start` runs an update
(:func:`ctmap.interfaces.api.state.apply_update`) in a thread and returns its id at once;
:meth:`Jobs.get` reports the job's ``stage`` (``queued`` while another update holds the lock,
``tracing`` while the update engine re-traces and rebuilds the maps, ``replanning``, ``done`` or
``failed``), its ``fraction`` done and, at the end, the update's answer or its error.

The engine reports no progress of its own, so within ``tracing`` the fraction is the elapsed time over
an estimate: the duration of the last update of the same kind on this server (an obstacle re-traces
every BS; a power change only rescales), or a first guess per base station before any. It is marked
``estimated: true`` and never reaches 1 before the stage ends.
"""

from __future__ import annotations

import itertools
import threading
import time

from ...errors import CTMapError, InvalidQuery
from .state import apply_update

FIRST_GUESS_S = {"trace": 20.0, "rescale": 0.5}  # per BS for a re-trace; per update for a rescale
TRACING_KINDS = {"add_obstacle", "remove_obstacle", "move_bs"}
MAX_JOBS = 64  # finished jobs kept for their answers


class Jobs:
    """The update jobs of one server."""

    def __init__(self):
        self._lock = threading.Lock()
        self._jobs: dict[str, dict] = {}
        self._ids = itertools.count(1)
        self._last_s: dict[str, float] = {}

    def _estimate(self, kind: str, n_bs: int) -> float:
        if kind in self._last_s:
            return self._last_s[kind]
        return FIRST_GUESS_S["trace"] * max(n_bs, 1) if kind == "trace" else FIRST_GUESS_S["rescale"]

    def start(self, state, change, replan, *, events: list[dict] | None = None, what: str = "update") -> dict:
        """Run ``apply_update(state, change, replan)`` in a thread; return the new job's report."""
        kind = "trace" if any(e.get("type") in TRACING_KINDS for e in events or []) else "rescale"
        n_bs = state.twin.n_bs
        job_id = f"u{next(self._ids)}"
        job = {"id": job_id, "what": what, "stage": "queued", "message": "waiting for the update before it",
               "fraction": 0.0, "estimated": True, "created": time.time(), "stage_started": time.monotonic(),
               "estimate_s": self._estimate(kind, n_bs), "estimate_from": "last update" if kind in self._last_s else "first guess",
               "elapsed_s": 0.0, "done": False,
               "result": None, "error": None, "routes": len(replan)}

        def stage(name: str, message: str):
            with self._lock:
                job["stage"], job["message"], job["stage_started"] = name, message, time.monotonic()

        def wrapped(live, save):
            stage("tracing", (f"re-tracing the radio maps of {n_bs} base station{'s' * (n_bs != 1)} and the walkable mask"
                              if kind == "trace" else "rescaling the stored radio maps"))
            t0 = time.monotonic()
            out = change(live, save)
            with self._lock:
                self._last_s[kind] = time.monotonic() - t0
            stage("replanning", f"re-planning {len(replan)} route{'s' * (len(replan) != 1)} on the new version"
                  if replan else "publishing the new version")
            return out

        def work():
            t0 = time.monotonic()
            try:
                result = apply_update(state, wrapped, replan)
                with self._lock:
                    job.update(stage="done", message="done", fraction=1.0, result=result, done=True)
            except CTMapError as e:
                with self._lock:
                    job.update(stage="failed", message=e.message, done=True,
                               error={"code": e.code, "message": e.message, "status": e.http_status})
            except Exception as e:  # a bug or a failure of the engine: reported, never lost
                with self._lock:
                    job.update(stage="failed", message=str(e), done=True,
                               error={"code": "UpdateFailed", "message": f"the update failed: {e}", "status": 500})
            finally:
                with self._lock:
                    job["elapsed_s"] = round(time.monotonic() - t0, 3)

        with self._lock:
            self._jobs[job_id] = job
            done = [k for k, j in self._jobs.items() if j["done"]]
            for k in done[:max(0, len(self._jobs) - MAX_JOBS)]:
                del self._jobs[k]
        threading.Thread(target=work, name=f"ctmap-update-{job_id}", daemon=True).start()
        return self.get(job_id)

    def get(self, job_id: str) -> dict:
        """The job's report: id, what, stage, message, fraction (0..1), estimated, elapsed_s, done,
        and at the end ``result`` (the update's answer) or ``error`` ({code, message})."""
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                raise InvalidQuery(f"no update job '{job_id}' on this server (finished jobs are kept for a while); "
                                   "start one with POST /api/twin/events?background=true")
            out = {k: v for k, v in job.items() if k not in ("stage_started", "created")}
            if not job["done"]:
                t = time.monotonic() - job["stage_started"]
                if job["stage"] == "tracing":
                    out["fraction"] = round(0.05 + 0.85 * min(t / max(job["estimate_s"], 1e-3), 0.99), 3)
                    out["stage_elapsed_s"] = round(t, 1)
                elif job["stage"] == "replanning":
                    out["fraction"] = 0.92
                else:
                    out["fraction"] = 0.0
                out["elapsed_s"] = round(time.time() - job["created"], 1)
            return out


def jobs_of(state) -> Jobs:
    """The :class:`Jobs` of a :class:`~ctmap.interfaces.api.state.ServerState` (made on first use)."""
    return state.attached("jobs", Jobs)
