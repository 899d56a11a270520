"""Settings of one ``ctmap reproduce`` run: :class:`ReproduceConfig` and its quick/full presets, the
paper's quoted numbers (:data:`PAPER`), the named pairs' names and colours, and the progress line
every step prints (stderr).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

# The paper's numbers, quoted for comparison (ctmap-paper.tex, Tables I-V and text).
PAPER = {
    "table1": [
        {"model": "Oracle Dijkstra (paper)", "coverage": 100.0, "optimality": 100.0, "success": 100.0, "edit_distance": 0.00},
        {"model": "Fine-tuned GPT-4o-mini (paper)", "coverage": 76.4, "optimality": 100.0, "success": 100.0, "edit_distance": 0.61},
        {"model": "Zero-shot GPT-4 (paper)", "coverage": 65.7, "optimality": 71.4, "success": 71.4, "edit_distance": 0.54},
    ],
    "table2_instruction": {"with": {"coverage": 103.9, "success": 100.0}, "without": {"coverage": 115.0, "success": 68.6}},
    "table3_signal": {"signal": {"coverage": 129.2, "edit_distance": 0.55}, "shortest_only": {"coverage": 73.7, "edit_distance": 0.54}},
    "table4_prompt": {"full": {"success": 94.0, "invalid": 6.0}, "no_system_prompt": {"success": 98.0, "invalid": 2.0}},
    "table5": [
        {"path": 1, "ctmap_mean": -43.2, "ctmap_std": 2.1, "baseline_mean": -52.8, "baseline_std": 3.4},
        {"path": 2, "ctmap_mean": -41.6, "ctmap_std": 1.7, "baseline_mean": -49.9, "baseline_std": 2.8},
        {"path": 3, "ctmap_mean": -45.0, "ctmap_std": 2.3, "baseline_mean": -46.2, "baseline_std": 2.4},
    ],
    "claims": {"cum_rss_ratio_max": 10.0, "mean_rss_gain_db_max": 9.0, "query_time_s": 0.3},
}

PAIR_NAMES = ("red", "orange", "purple")
PAIR_COLOURS = {"red": "#d62728", "orange": "#ff7f0e", "purple": "#9467bd"}
QUICK_RAYS_PER_BS = 2_000_000  # --quick: two fifths of the default 5e6 rays per BS
STRONG = "inverse-signal"


@dataclass
class ReproduceConfig:
    """Sizes of one reproduction run. ``quick`` is the same pipeline, smaller (160 dataset pairs, three
    tiny models trained side by side on the 2 cores, 3 scored queries, rows predicted on 2 workers, a
    5 s decoding cap), meant to finish within 5 minutes on this 2-core machine from a fresh twin build
    (docs/RESULTS.md has the measurement)."""

    out: Path
    quick: bool = False
    seed: int = 0
    twin_dir: Path | None = None
    random_pairs: int = 1000
    dataset_pairs: int = 1000
    model_preset: str = "default"
    latency_queries: int = 100
    model_queries: int | None = None  # test queries the route model is scored on (None: the whole split)
    ablation_constrained: bool = True  # also score the ablation variants with constrained decoding
    beam: int = 8  # constrained-decoding beam width (1 = greedy with back-up)
    # routes drawn from the model besides the beam's, for the row that answers with the cheapest
    # (0: no such row)
    samples: int = 16
    astar: bool = True  # a row with the A* search: the model's most likely route (``--search astar``)
    decode_time_limit_s: float | None = 40.0  # cap of constrained decoding per query (unfinished = failure)
    untuned_constrained: bool = True  # score the untuned model with constrained decoding too
    # cap per query of the rows that read a model off its training (the untuned model, the system
    # prompt dropped at inference): such a policy wanders until its cap or its length budget
    unfamiliar_limit_s: float = 6.0
    workers: int = 2  # processes predicting the route-model rows in parallel (1: in this process)
    # processes training the three route models side by side (1: one after the other, here); the
    # default preset trains on 2 threads, so only the quick mode's one-thread tiny models go side by side
    train_workers: int = 1
    # score a route model whose training stopped on its wall-clock safety cap (refused by default)
    allow_capped: bool = False

    @classmethod
    def make(cls, out, quick=False, seed=0, twin_dir=None) -> "ReproduceConfig":
        if quick:
            return cls(Path(out), True, seed, Path(twin_dir) if twin_dir else None, random_pairs=200,
                       dataset_pairs=160, model_preset="tiny", latency_queries=30, model_queries=3,
                       ablation_constrained=False, beam=1, samples=4, untuned_constrained=False,
                       decode_time_limit_s=5.0, workers=2, train_workers=2)
        return cls(Path(out), False, seed, Path(twin_dir) if twin_dir else None)


def _progress(msg: str) -> None:
    print(f"[reproduce {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)
