"""The public entry points of decoding: one record, many records, one route for ``ctmap ask``.

:func:`decode_record` prepares a record's query (:class:`~ctmap.routelm.decode.options.Query`) and
hands it to the strategy of its options (:data:`STRATEGIES`, keyed by
:attr:`~ctmap.routelm.decode.options.DecodeOptions.strategy`: one function per strategy, no other
dispatch); when a strategy returns several routes (the search's and its draws), :func:`cheapest_route`
chooses. :func:`predict_record` and :func:`predict` take the options as keywords (the fields of
:class:`~ctmap.routelm.decode.options.DecodeOptions`), :func:`generate_route` one query written as
the dataset's messages.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from ...errors import InvalidQuery
from ...semantic.routetext import SYSTEM_PROMPT, check_route_text, record_cost, route_text_cells, user_query
from ...twin.model import Twin
from .astar import astar_texts
from .beam import beam_texts, draws_only_texts
from .free import free_texts
from .loading import RouteModel, load_model
from .options import DecodeOptions, Query, _need_twin
from .waypoints import waypoint_texts

# the strategies, by DecodeOptions.strategy: (rm, query, options) -> route texts (the first the strategy's own)
STRATEGIES: dict[str, Callable[[RouteModel, Query, DecodeOptions], list[str]]] = {
    "free": free_texts, "waypoints": waypoint_texts, "beam": beam_texts, "astar": astar_texts,
    "draws": draws_only_texts}


def predict_record(rm: RouteModel, record: dict, decoding: str = "constrained", twin=None, **options) -> str:
    """The model's route text for one record's query (the ``text`` of a prediction line).

    ``options``: the fields of :class:`~ctmap.routelm.decode.options.DecodeOptions` (``system``,
    ``beam``, ``time_limit_s``, ``context``, ``samples``, ``temperature``, ``seed``, ``search``,
    ``passes``). ``time_limit_s`` caps constrained decoding per query (an unfinished route is
    returned); ``context``: what the model reads before each move (package docstring); ``search``:
    ``beam`` (:func:`decode_constrained`, width ``beam``) or ``astar``, the model's most likely route
    (:func:`decode_most_likely`). With ``samples``, constrained decoding also draws that many routes
    from the model (:func:`sample_constrained`, at ``temperature``, seeded by ``seed``, within the
    same time cap) and returns the one of the search's route and the draws that costs least under
    the query's objective (:func:`cheapest_route`): the model writes every candidate, the objective
    only chooses."""
    return decode_record(rm, record, twin, DecodeOptions(decoding, **options))


def decode_record(rm: RouteModel, record: dict, twin, options: DecodeOptions) -> str:
    """:func:`predict_record` with its options made: the route text of the strategy of ``options``."""
    return decode_record_notes(rm, record, twin, options)[0]


def decode_record_notes(rm: RouteModel, record: dict, twin, options: DecodeOptions) -> tuple[str, dict]:
    """:func:`decode_record` and what the strategy noted of its answer (:attr:`Query.notes`): for
    ``search="astar"`` the pass that answered (``astar_pass``, ``astar_weight``); when the strategy
    drew routes (``samples``), ``answer``: ``search`` when its search's own route won the choice by
    the objective (or no draw finished), else ``draw`` (always ``draw`` for ``search="draws"``)."""
    q = _query(rm, record, twin, options)
    texts = STRATEGIES[options.strategy](rm, q, options)
    best = cheapest_route(twin.grid(), texts, q.start, q.end, record) if len(texts) > 1 else texts[0]
    if options.samples:
        q.notes["answer"] = "draw" if options.strategy == "draws" or best is not texts[0] else "search"
    return best, q.notes


def _query(rm: RouteModel, record: dict, twin, opts: DecodeOptions) -> Query:
    """The query of ``record`` as the strategies read it; an observing model is shown the twin."""
    meta = record.get("meta", {})
    start, end = meta.get("start"), meta.get("end")
    msgs = record["messages"]
    if rm.tok is None:  # pretrained + LoRA: text in, text out
        if opts.decoding == "constrained":
            raise InvalidQuery("constrained decoding needs the task tokenizer (a model trained without "
                               "--base-model); use --decoding free or waypoints")
        return Query(record, twin, start, end)
    if rm.observes:
        _need_twin(twin, rm)
        rm.see(twin)
    prompt = rm.tok.encode_prompt(msgs, system=opts.system)
    start, end = start or rm.tok.origin(msgs), end or rm.tok.destination(msgs)  # a record without meta
    prompt_at = _prompt_from(rm, msgs, end, opts.system) if opts.context == "step" else None
    return Query(record, twin, start, end, prompt, prompt_at)


def cheapest_route(grid, texts: list[str], start, end, record: dict) -> str:
    """The route text of ``texts`` with the least ``J`` under the record's objective
    (:func:`ctmap.semantic.routetext.record_cost`, the cost the harness scores), among those the
    harness's checks pass (with its segment limit, the record's waypoint spacing); the first text
    on ties, and when none passes."""
    seg = record.get("meta", {}).get("waypoint_spacing_m")
    best, best_j = texts[0], float("inf")
    for text in texts:
        cells, _ = check_route_text(grid, text, start, end, max_segment_m=seg)
        if cells is not None and (j := record_cost(grid, cells, record)) < best_j:
            best, best_j = text, j
    return best


def _prompt_from(rm: RouteModel, messages: list[dict], end, system: bool):
    """``pos -> prompt ids`` of the record's query asked from ``pos`` instead of its start (same
    system message, the dataset's user template): what the model reads at each waypoint in context step."""
    sys_msgs = [m for m in messages if m.get("role") == "system"]
    return lambda pos: rm.tok.encode_prompt(sys_msgs + [{"role": "user", "content": user_query(pos, end)}],
                                            system=system)


def predict(records: list[dict], model_dir, decoding: str = "constrained", twin=None, *, progress=None,
            model: RouteModel | None = None, **options) -> list[dict]:
    """Predictions ``[{"id", "text"}]`` for dataset records (feed them to the evaluation harness).

    ``twin`` (Twin or directory; default: the one recorded at training) is needed by the
    constrained and waypoint modes; ``model`` overrides ``model_dir`` (e.g. an untuned copy);
    ``progress`` receives a line about every 10 s. ``options``: the fields of
    :class:`~ctmap.routelm.decode.options.DecodeOptions`, as for :func:`predict_record`:
    ``system=False`` drops the system prompt at inference; ``beam`` is the constrained beam width;
    ``context`` is what the model reads before each move (``step`` or ``route``, package docstring);
    ``samples``, ``temperature``, ``seed``: draws of constrained decoding; ``search``: ``beam``,
    ``astar`` or ``draws`` (the draws alone); ``time_limit_s``: the cap of constrained decoding per query
    (default :data:`~ctmap.routelm.decode.options.DEFAULT_TIME_LIMIT_S`). A prediction whose query ran
    until the cap carries ``"capped": true``; one of ``search="astar"`` says which pass answered
    (``astar_pass``: exact, greedy or unfinished; ``astar_weight``), one with draws whether its search's
    route or a draw won (``answer``: search or draw; :func:`decode_record_notes`).
    """
    rm = model or load_model(model_dir)
    if isinstance(twin, (str, Path)) or (twin is None and (decoding != "free" or rm.observes) and rm.run.twin_dir):
        twin = Twin.load(twin or rm.run.twin_dir)
    if not records:
        return []
    opts = DecodeOptions(decoding, **options)
    out = []
    capped = 0
    cap = opts.time_limit_s if decoding == "constrained" else None
    t0 = last = time.time()
    for n, rec in enumerate(records, 1):
        q0 = time.perf_counter()
        text, notes = decode_record_notes(rm, rec, twin, opts)
        row = {"id": rec.get("id"), "text": text, **notes}
        if cap is not None and time.perf_counter() - q0 >= cap:  # the search ran until its deadline
            row["capped"] = True
            capped += 1
        out.append(row)
        if progress and (time.time() - last > 10 or n == len(records)):
            progress(f"{decoding}: {n}/{len(records)} queries, {time.time() - t0:.0f}s"
                     + (f", {capped} stopped at the {cap:g} s cap" if cap is not None else ""))
            last = time.time()
    return out


def generate_route(model_dir, twin, start_cell, end_cell, decoding: str = "constrained", *, beam: int = 4,
                   search: str | None = None, time_limit_s: float | None = 30.0) -> list:
    """The model's route from ``start_cell`` to ``end_cell`` (cells ``(ix, iy)``), as a list of cells.

    The product path of ``ctmap ask --provider routelm``: the query is written as the dataset's
    system and user messages, decoded, parsed and rasterised. The caller validates it (a free
    decode may be invalid, an unfinished one ends short) and falls back to the planner when needed.
    ``search``: ``None`` takes the model's most likely route (``astar``) from a model trained with
    Markov attention, else the beam of width ``beam``; ``time_limit_s`` caps constrained decoding.
    """
    rec = {"id": "ask", "messages": [{"role": "system", "content": SYSTEM_PROMPT},
                                     {"role": "user", "content": user_query(start_cell, end_cell)}],
           "meta": {"start": [int(start_cell[0]), int(start_cell[1])], "end": [int(end_cell[0]), int(end_cell[1])],
                    "objective": "inverse-signal"}}
    rm = load_model(model_dir)
    if search is None:
        search = "astar" if rm.markov else "beam"
    text = decode_record(rm, rec, twin, DecodeOptions(decoding, beam=beam, search=search, time_limit_s=time_limit_s))
    return [tuple(map(int, c)) for c in route_text_cells(text)]
