"""Live-update endpoints: ``POST /api/twin/events`` (apply events, re-plan routes), ``POST
/api/twin/rollback`` (restore an earlier version's maps as a new version) and ``GET /api/twin/versions``
(the version log). The work is :func:`ctmap.interfaces.api.state.apply_update`; this module only
turns requests into calls of the update engine (:class:`ctmap.twin.live.LiveTwin`)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from ....errors import InvalidEvent
from ..deps import ERR, State, ok
from ..jobs import jobs_of
from ..responses import json_response
from ..schemas import EventsBody, RollbackBody, UpdateAnswer
from ..state import apply_update, updates_refused

router = APIRouter()

# 501 stays declared so that the OpenAPI schema is unchanged; the update engine always ships now
UPDATE_RESPONSES = {**ok(UpdateAnswer), 409: ERR, 501: ERR}


@router.post(
    "/api/twin/events",
    summary="Apply live updates (BS power, on/off, position; obstacles) and re-plan routes",
    responses=dict(UPDATE_RESPONSES),
)
def events(body: EventsBody, state: State,
           background: Annotated[bool, Query(description="answer 202 with a job at once; follow it at "
                                             "GET /api/twin/jobs/{id} (stage, fraction, then the answer)")] = False):
    refused = updates_refused(state)
    if refused is not None:
        return refused
    evs = [e.model_dump(exclude_none=True) for e in body.events]

    def change(live, save):
        return [live.apply(ev, who="api", save=save) for ev in evs]

    if background:
        state.live.prevalidate(evs)  # a bad event is a 4xx now, not a failed job
        what = ", ".join(ev["type"] for ev in evs)
        return json_response(jobs_of(state).start(state, change, body.replan, events=evs, what=what), status_code=202)
    return json_response(apply_update(state, change, body.replan))


@router.get("/api/twin/jobs/{job_id}", summary="Progress of a background update: stage, fraction, then its answer",
            responses={200: {"description": "the job"}, 422: ERR})
def job(job_id: str, state: State):
    return json_response(jobs_of(state).get(job_id))


@router.post(
    "/api/twin/rollback",
    summary="Restore an earlier version's maps exactly (recorded as a new version) and re-plan routes",
    responses=dict(UPDATE_RESPONSES),
)
def rollback(body: RollbackBody, state: State):
    refused = updates_refused(state)
    if refused is not None:
        return refused
    if body.version == state.current.version:
        raise InvalidEvent(f"the twin is already at version {body.version}; nothing to roll back")
    return json_response(apply_update(
        state, lambda live, save: [live.rollback(body.version, save=save)], body.replan))


@router.get("/api/twin/versions", summary="The version log: the build and every applied update")
def versions(state: State):
    return json_response({"versions": state.versions()})
