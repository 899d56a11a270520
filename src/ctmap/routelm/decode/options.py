"""The interface of the decoding strategies: their options (:class:`DecodeOptions`) and query (:class:`Query`).

Every strategy is a function ``(rm, query, options) -> list of route texts`` (the first the
strategy's own route; more only when constrained decoding also draws routes), registered in
:data:`ctmap.routelm.decode.entry.STRATEGIES` under :attr:`DecodeOptions.strategy`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from ...errors import InvalidQuery

DECODINGS = ("free", "constrained", "waypoints")
# how constrained decoding chooses among valid moves; "draws": no search, only the ``samples`` draws
# (the cheapest by the query's objective answers: the peer of a search + draws row)
SEARCHES = ("beam", "astar", "draws")
CONTEXTS = ("step", "route")

# greediness of the successive A* passes (nats per cell of straight-line distance to the destination):
# a very greedy pass, so that a route exists within seconds, a greedy one, then the exact one (measured
# on the first 20 test queries, full model, default twin: 0.05 alone 92.9 % coverage at 4.2 s per
# query, with the exact pass after it 94.5 % at 8.8 s; 0.2 found p00055's route in 2.3 s, 0.63 of the
# oracle's coverage against 0.95 exact: it follows the straight line into a courtyard)
ASTAR_PASSES = (0.2, 0.05, 0.0)


def _check_temperature(temperature: float) -> None:
    if not temperature > 0:
        raise InvalidQuery(f"the sampling temperature must be positive, got {temperature}")


#: The default cap of constrained decoding per query, seconds: a user gets an answer (or a counted
#: failure) within it, whatever the model; ``--time-limit`` / ``time_limit_s`` overrides it (None: no cap).
DEFAULT_TIME_LIMIT_S = 60.0


@dataclass(frozen=True)
class DecodeOptions:
    """How to decode a query (checked when made; InvalidQuery names a bad value).

    decoding : one of :data:`DECODINGS`. system : keep the record's system prompt in the prompt.
    beam : the beam width of ``search="beam"`` (1: greedy with back-up). search : one of
    :data:`SEARCHES` (constrained decoding). time_limit_s : the cap of constrained decoding per
    query, seconds (default :data:`DEFAULT_TIME_LIMIT_S`; None: none; a query that reaches it returns
    its best unfinished route, which the harness scores as a failure). context : what the model reads
    before each move, one of :data:`CONTEXTS`. samples : routes also drawn by constrained decoding
    (0: none), at ``temperature``, seeded by ``seed``. passes : the A* passes (nats per cell of
    straight-line distance; :data:`ASTAR_PASSES`).
    """

    decoding: str = "constrained"
    system: bool = True
    beam: int = 4
    time_limit_s: float | None = DEFAULT_TIME_LIMIT_S
    context: str = "step"
    samples: int = 0
    temperature: float = 1.0
    seed: int = 0
    search: str = "beam"
    passes: tuple[float, ...] = ASTAR_PASSES

    def __post_init__(self):
        if self.decoding not in DECODINGS:
            raise InvalidQuery(f"unknown decoding '{self.decoding}'; choose one of {', '.join(DECODINGS)}")
        if self.context not in CONTEXTS:
            raise InvalidQuery(f"unknown context '{self.context}'; choose one of {', '.join(CONTEXTS)}")
        if self.search not in SEARCHES:
            raise InvalidQuery(f"unknown search '{self.search}'; choose one of {', '.join(SEARCHES)}")
        if self.samples < 0 or (self.samples and self.decoding != "constrained"):
            raise InvalidQuery(f"samples={self.samples}: draws are a count (0 or more) and apply to constrained "
                               "decoding only")
        if self.samples:
            _check_temperature(self.temperature)
        if self.search == "draws" and not (self.decoding == "constrained" and self.samples >= 1):
            raise InvalidQuery("search 'draws' answers with the cheapest of the draws alone: it needs constrained "
                               "decoding and samples of 1 or more")
        if self.time_limit_s is not None and not self.time_limit_s > 0:
            raise InvalidQuery(f"the time limit per query must be a positive number of seconds, got {self.time_limit_s}")

    @property
    def strategy(self) -> str:
        """The key of the strategy that decodes: the search of constrained decoding, else the decoding."""
        return self.search if self.decoding == "constrained" else self.decoding


@dataclass(frozen=True)
class Query:
    """One record's query as the strategies read it.

    record : the dataset record (its ``messages`` and ``meta``). twin : the Twin (None when not
    needed). start, end : its end cells ``(ix, iy)`` (``meta``, else the user message's).
    prompt : its prompt ids (None for a pretrained model's text prompt). prompt_at : ``pos ->
    prompt ids`` of the query asked from ``pos`` (context ``step``; None in context ``route``).
    notes : what the strategy says about how it answered, copied into the prediction line (the A*
    pass that answered, whether a draw won; :func:`ctmap.routelm.decode.entry.predict`).
    """

    record: dict
    twin: object
    start: object
    end: object
    prompt: list[int] | None = None
    prompt_at: Callable | None = None
    notes: dict = field(default_factory=dict)

    @property
    def messages(self) -> list[dict]:
        return self.record["messages"]

    @property
    def objective(self) -> str:
        return self.record.get("meta", {}).get("objective", "inverse-signal")


def _need_twin(twin, rm) -> None:
    """InvalidQuery unless ``twin`` is given and is a grid the model ``rm`` reads: the one it was
    trained on, or for a map-agnostic model any twin within its tokenizer's span."""
    if twin is None:
        raise InvalidQuery("constrained and waypoint decoding, and models that observe the twin, need the twin "
                           "(pass --twin DIR)")
    if rm.tok is None:
        return
    if rm.run.preset.get("agnostic"):
        if twin.nx > rm.tok.nx or twin.ny > rm.tok.ny:
            raise InvalidQuery(f"the twin is {twin.nx} x {twin.ny} cells, larger than the {rm.tok.nx} x {rm.tok.ny} "
                               "this map-agnostic model reads: use a smaller window (ctmap twin build --size)")
    elif (twin.nx, twin.ny) != (rm.tok.nx, rm.tok.ny):
        raise InvalidQuery(f"the twin is {twin.nx} x {twin.ny} cells but the model was trained on "
                           f"{rm.tok.nx} x {rm.tok.ny}: use the twin the model was trained on, or train a "
                           "map-agnostic model (a preset with agnostic=True) to read any twin")
