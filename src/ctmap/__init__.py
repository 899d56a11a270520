"""CTMap: connectivity-aware navigation over a ray-traced radio digital twin.

Pipeline: an area becomes a :class:`Twin` (``ctmap.twin``), a Twin becomes a :class:`Grid`
(``ctmap.routing``), a Grid answers route requests with :class:`Route` objects, and the semantic layer
(``ctmap.semantic``) turns words into requests and routes into answers.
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
from .twin.model import BaseStation, Landmark, Twin  # noqa: F401

__version__ = "0.1.0"


def __getattr__(name):  # lazy: importing ctmap stays cheap
    if name in ("Grid", "Route"):
        from . import routing

        return getattr(routing, name)
    raise AttributeError(name)
