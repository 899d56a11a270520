"""CTMap: connectivity-aware navigation over a ray-traced radio digital twin.

Pipeline: an area becomes a :class:`Twin` (``ctmap.twin``), a Twin becomes a :class:`Grid`
(``ctmap.routing``), a Grid answers route requests with :class:`Route` objects, and the semantic layer
(``ctmap.semantic``) turns words into requests and routes into answers.

:func:`ask` (``ctmap.ask``) is the semantic layer's :func:`ctmap.semantic.ask.ask` with the route
language model of ``ctmap.routelm`` composed in (``provider="routelm"``, ``model_dir=``, ``decoding=``).
"""

from . import _llvm  # noqa: F401  (sets DRJIT_LIBLLVM_PATH before mitsuba/sionna can be imported)
from .errors import (  # noqa: F401
    CTMapError,
    InsideBuilding,
    InvalidQuery,
    InvalidTwin,
    NoRoute,
    NotUnderstood,
    OutOfBounds,
    TooBig,
)
from ._version import __version__  # noqa: F401
from .twin.model import BaseStation, Landmark, Twin  # noqa: F401


def __getattr__(name):  # lazy: importing ctmap stays cheap
    if name in ("Grid", "Route"):
        from . import routing  # lazy: numba kernels (about 1 s at import)

        return getattr(routing, name)
    raise AttributeError(name)


def ask(twin, text: str, provider: str = "parser", *, snap: bool = False, llm=None, client=None,
        model_dir=None, decoding: str = "constrained", phrase: bool = False) -> dict:
    """Answer a route question on ``twin``: :func:`ctmap.semantic.ask.ask` with the route model composed in.

    With ``provider="routelm"`` the route language model in ``model_dir`` proposes the route
    (:func:`ctmap.routelm.generate_route` with ``decoding``: ``constrained``, ``free`` or
    ``waypoints``); an invalid or unavailable model, or ``model_dir=None``, falls back to the
    planner with a warning. The other keywords and the result (``{request, route, answer,
    warnings}``, the JSON of ``ctmap ask --json``) are those of :func:`ctmap.semantic.ask.ask`.
    """
    from . import routelm  # lazy: numba at import, PyTorch on use
    from .semantic.ask import ask as semantic_ask  # lazy: numba (routing) at import

    route_model = None if model_dir is None else routelm.route_model(model_dir, decoding)
    return semantic_ask(twin, text, provider, snap=snap, llm=llm, client=client, model_dir=model_dir,
                        decoding=decoding, phrase=phrase, route_model=route_model)
