"""Module 4a of CTMap: words in, route out; the paper's dataset; the evaluation harness.

- :class:`RouteRequest` (:mod:`.request`) and :func:`parse_query` (:mod:`.parser`, the offline reader;
  its phrase tables in :mod:`.phrases`, landmark-name matching in :mod:`.landmarks`);
- :func:`ask` (:mod:`.ask`): question -> request -> route -> grounded answer (:mod:`.answer`);
  providers ``parser``, ``openai`` (:mod:`.llm`), ``routelm`` (the route model is handed in:
  :func:`ctmap.ask` supplies the one of :mod:`ctmap.routelm`);
- :mod:`.dataset`: :func:`~.dataset.build_dataset`; :mod:`.routetext` (the route-text format):
  :func:`~.routetext.format_route_text`, :func:`~.routetext.parse_route_text`;
- :mod:`.evaluate`: :func:`~.evaluate.evaluate` (the paper's Table I metrics);
- :mod:`.finetune`: OpenAI fine-tuning and predictions.

``ctmap.semantic.ask`` and ``ctmap.semantic.evaluate`` are the functions; their modules are
``import``-ed by their full names (``from ctmap.semantic.ask import ask``).
"""

from .ask import ask  # noqa: F401
from .dataset import build_dataset  # noqa: F401
from .evaluate import evaluate  # noqa: F401
from .parser import parse_query  # noqa: F401
from .request import OBJECTIVES, RouteRequest  # noqa: F401
from .routetext import format_route_text, parse_route_text  # noqa: F401
