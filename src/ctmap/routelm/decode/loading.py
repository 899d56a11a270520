"""Loading a trained route model: :class:`RouteModel`, :func:`load_model`, :func:`untuned_copy`.

A model directory ``M/`` (written by :func:`ctmap.routelm.train.train`) holds the weights, the
tokenizer and ``run.json``; the run file is read once, into a typed :class:`TrainingRun`, which is
what every decoder reads of the training (its learned bounds, whether it observes, its preset).
PyTorch, transformers and peft are imported lazily.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType

from ...errors import InvalidInput, InvalidQuery
from ..model import FLAGS, Preset, build_model, set_threads
from ..tokenizer import RouteTokenizer


@dataclass(frozen=True)
class TrainingRun:
    """What decoding reads of a model's training run (``M/run.json``), read once.

    preset : the preset's fields (:class:`~ctmap.routelm.model.Preset`, as a dict; ``markov`` among them).
    observe : the model reads the twin's cell observations; observe_version : their version at training.
    base_model : path of the pretrained checkpoint of a LoRA-tuned model (None: the task model).
    twin_dir : the twin the model was trained on (None when it was given as an object).
    max_segment : the longest segment of the training answers (cells; None when not recorded).
    detour : the largest detour ratio of the training answers (segments over their lower bound).
    max_tokens : the longest training sequence (tokens; None when not recorded).
    n_positions : the model's context (tokens), when its config does not say.
    answer_rss : the answers carry an RSS column. untuned : fresh weights (:func:`untuned_copy`).
    raw : the whole run file as read (read-only), for what decoding does not use.
    """

    preset: dict = field(default_factory=dict)
    observe: bool = False
    observe_version: object = None
    base_model: str | None = None
    twin_dir: str | None = None
    max_segment: float | None = None
    detour: float = 4.0
    max_tokens: int | None = None
    n_positions: int = 2048
    answer_rss: bool = True
    untuned: bool = False
    raw: Mapping = field(default_factory=lambda: MappingProxyType({}), repr=False, compare=False)

    @classmethod
    def from_dict(cls, run: Mapping) -> "TrainingRun":
        """The record of a run file's mapping (missing keys take the defaults above)."""
        run = dict(run)
        return cls(preset=dict(run.get("preset") or {}), observe=bool(run.get("observe")),
                   observe_version=run.get("observe_version"), base_model=run.get("base_model"),
                   twin_dir=run.get("twin_dir"), max_segment=run.get("max_segment"),
                   detour=run.get("detour", 4.0), max_tokens=run.get("max_tokens"),
                   n_positions=run.get("n_positions", 2048), answer_rss=bool(run.get("answer_rss", True)),
                   untuned=bool(run.get("untuned")), raw=MappingProxyType(run))


@dataclass
class RouteModel:
    """A trained route model loaded from its directory ``M`` (``run``: its :class:`TrainingRun`;
    a run file's mapping is accepted and read into one)."""

    model: object
    tok: RouteTokenizer | None
    run: TrainingRun
    path: Path
    hf_tok: object = None

    seen: object = None  # the RSS map whose observations the model reads now

    def __post_init__(self):
        if not isinstance(self.run, TrainingRun):
            self.run = TrainingRun.from_dict(self.run)

    @property
    def observes(self) -> bool:
        return self.run.observe

    def see(self, twin) -> None:
        """Let an observing model read ``twin`` (its cell observations; recomputed when the map changes)."""
        if self.observes and self.seen is not twin.rss_dbm:
            from ..observe import cell_features  # lazy: pulls torch

            self.model.set_features(cell_features(twin.walkable, twin.rss_dbm), twin.walkable)
            self.seen = twin.rss_dbm

    @property
    def bounds(self) -> tuple[int, int]:
        """``(nx, ny)`` of the map the model reads now: the twin it was shown (:meth:`see`), else its tokenizer's grid."""
        if self.seen is not None:
            return int(self.seen.shape[1]), int(self.seen.shape[0])
        return self.tok.nx, self.tok.ny

    @property
    def markov(self) -> bool:
        """Trained with Markov attention (each waypoint reads the query and itself only)."""
        return self.tok is not None and bool(self.run.preset.get("markov"))

    @property
    def n_positions(self) -> int:
        return int(getattr(self.model.config, "n_positions", 0) or self.run.n_positions)

    @property
    def max_segment(self) -> float:
        """The longest segment a decoder writes (cells): the training answers', else the tokenizer's longest move."""
        return float(self.run.max_segment if self.run.max_segment is not None else self.tok.max_step)


def load_model(model_dir) -> RouteModel:
    """Load ``M/`` written by :func:`ctmap.routelm.train.train` (cached per resolved path)."""
    return _load_cached(str(Path(model_dir).resolve()))


@lru_cache(maxsize=4)
def _load_cached(path: str) -> RouteModel:
    p = Path(path)
    if not (p / "run.json").is_file() or not (p / "model").is_dir():
        raise InvalidInput(f"{p} is not a trained route model (no run.json / model/; train one with `ctmap train`)")
    run = TrainingRun.from_dict(json.loads((p / "run.json").read_text()))
    set_threads(1)  # one-token steps gain nothing from threads, and lose much on a shared CPU
    if run.base_model:
        from peft import PeftModel  # lazy: pulls torch
        from transformers import AutoModelForCausalLM, AutoTokenizer

        base = AutoModelForCausalLM.from_pretrained(run.base_model, local_files_only=True)
        model = PeftModel.from_pretrained(base, str(p / "model"))
        hf_tok = AutoTokenizer.from_pretrained(str(p / "hf_tokenizer"), local_files_only=True)
        model.eval()
        return RouteModel(model, None, run, p, hf_tok)
    tok = RouteTokenizer.load(p / "tokenizer.json")
    model = read_task_model(p, run, tok)
    model.eval()
    return RouteModel(model, tok, run, p)


def read_task_model(p: Path, run: TrainingRun, tok: RouteTokenizer):
    """A fresh copy of the task model's weights in ``p/model`` (wrapped in its observation layer
    when it observes): what loading and the adaptation of a trained model (``train(init_model=)``) read."""
    from transformers import GPT2LMHeadModel  # lazy: pulls torch

    model = GPT2LMHeadModel.from_pretrained(str(p / "model"))
    if run.observe:
        from ..observe import VERSION, ObservingLM  # lazy: pulls torch

        if run.observe_version != VERSION:
            raise InvalidInput(f"{p} was trained on observations of version {run.observe_version}, "
                               f"this CTMap computes version {VERSION}: train the model again")
        model = ObservingLM(model, tok, **{k: bool(run.preset.get(k)) for k in FLAGS})
        model.load_projection(p / "model")
    return model


def untuned_copy(rm: RouteModel, seed: int = 0) -> RouteModel:
    """The same architecture and tokenizer with fresh (untrained) weights: the zero-shot analogue."""
    if rm.tok is None:
        raise InvalidQuery("the untuned copy is defined for task-tokenizer models only")
    preset = Preset(**{**rm.run.preset, "observe": rm.observes})
    model = build_model(rm.tok, preset, n_positions=rm.n_positions, seed=seed)
    model.eval()
    return RouteModel(model, rm.tok, dataclasses.replace(rm.run, untuned=True), rm.path)
