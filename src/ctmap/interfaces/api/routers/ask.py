"""``POST /api/ask``: a route request in words, answered like ``ctmap ask --json`` by
:func:`ctmap.semantic.ask.ask` (request, route, grounded answer, warnings), under the same search
budget and wall-time limit as ``POST /api/route``."""

from __future__ import annotations

from fastapi import APIRouter

from ....semantic.ask import ask
from ..deps import ERR, State, ok
from ..limits import check_budget, run_bounded
from ..responses import json_response
from ..schemas import AskAnswer, AskBody

router = APIRouter()


# 501 stays declared so that the OpenAPI schema is unchanged; the semantic layer always ships now
@router.post("/api/ask", summary="A route request in words (= ctmap ask --json)", responses={**ok(AskAnswer), 501: ERR})
async def ask_route(body: AskBody, state: State):
    t = state.twin
    check_budget(state.limits, t, ["inverse-signal"])  # at least one search (.limits); the words choose which
    return json_response(await run_bounded(state.pool, state.limits, lambda: ask(t, body.query, snap=body.snap)))
