"""The route language model (module 4b): a causal LM that writes routes, and three ways to decode it.

* :func:`train` — fit a small GPT-2 (task tokenizer, trained from scratch) or LoRA-tune a local
  pretrained checkpoint on a dataset's ``train.jsonl``; writes ``M/`` (model, tokenizer, run.json
  with config and data hash, loss curve), resumable.
* :func:`predict` — ``[{"id", "text"}]`` predictions for dataset records with ``decoding`` one of
  ``free``, ``constrained`` (valid by construction), ``waypoints`` (planner joins the model's
  waypoints); feed them to :func:`ctmap.semantic.evaluate.evaluate`.
* :func:`generate_route` — one route as cells, for ``ctmap ask --provider routelm``; :func:`route_model`
  hands it to :func:`ctmap.semantic.ask.ask`.
"""

import functools

from ..fileio import read_jsonl as read_records  # the former name of the one JSONL reader
from .decode import DECODINGS, generate_route, load_model, predict, predict_record, untuned_copy
from .model import PRESETS, Preset, build_model
from .tokenizer import RouteTokenizer
from .train import train

__all__ = ["train", "predict", "predict_record", "generate_route", "route_model", "load_model", "untuned_copy", "DECODINGS",
           "PRESETS", "Preset", "build_model", "RouteTokenizer", "read_records"]


def route_model(model_dir, decoding: str = "constrained"):
    """The route model in ``model_dir`` as the callable ``(twin, start_cell, end_cell) -> cells`` that
    :func:`ctmap.semantic.ask.ask` is handed (``route_model=``): :func:`generate_route` with ``decoding``."""
    return functools.partial(generate_route, model_dir, decoding=decoding)
