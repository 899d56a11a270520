"""``POST /api/ask``: a route request in words, answered like ``ctmap ask --json`` by
:func:`ctmap.semantic.ask.ask` (request, route, grounded answer, warnings)."""

from __future__ import annotations

from fastapi import APIRouter

from ....semantic.ask import ask
from ..deps import ERR, State, ok
from ..responses import json_response
from ..schemas import AskAnswer, AskBody

router = APIRouter()


# 501 stays declared so that the OpenAPI schema is unchanged; the semantic layer always ships now
@router.post("/api/ask", summary="A route request in words (= ctmap ask --json)", responses={**ok(AskAnswer), 501: ERR})
def ask_route(body: AskBody, state: State):
    return json_response(ask(state.twin, body.query, snap=body.snap))
