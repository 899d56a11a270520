"""Module 4a of CTMap: words in, route out; the paper's dataset; the evaluation harness.

- :class:`RouteRequest` (:mod:`.request`) and :func:`parse_query` (:mod:`.parser`, the offline reader);
- :func:`ask` (:mod:`.ask`): question -> request -> route -> grounded answer (providers ``parser``,
  ``openai`` (:mod:`.llm`), ``routelm``);
- :mod:`.dataset`: :func:`~.dataset.build_dataset`, :func:`~.dataset.format_route_text`,
  :func:`~.dataset.parse_route_text`;
- :mod:`.evaluate`: :func:`~.evaluate.evaluate` (the paper's Table I metrics);
- :mod:`.finetune`: OpenAI fine-tuning and predictions.
"""

from .request import OBJECTIVES, RouteRequest  # noqa: F401


def __getattr__(name):  # lazy: the parser, ask and the harness import their dependencies on use
    if name == "parse_query":
        from .parser import parse_query

        return parse_query
    if name == "ask":
        from .ask import ask

        return ask
    if name in ("build_dataset", "format_route_text", "parse_route_text"):
        from . import dataset

        return getattr(dataset, name)
    if name == "evaluate":
        from .evaluate import evaluate

        return evaluate
    raise AttributeError(name)
