"""Settings of one ``ctmap reproduce`` run: :class:`ReproduceConfig` and its quick/full presets, the
paper's quoted numbers (:data:`PAPER`), the named pairs' names and colours, and the progress line
every step prints (stderr).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InvalidQuery
from ..routelm.model import PRESETS, Preset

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

#: the reproduction's own route-model presets besides :data:`ctmap.routelm.model.PRESETS`: quick mode's
#: models are the tiny preset made map-agnostic with sight (so the full one reads the unseen areas), in
#: half its epochs (a step of it costs about twice the tiny preset's, measured here), and its adaptation
#: is the adapt preset's schedule without recovery examples, on one thread
QUICK_PRESETS: dict[str, Preset] = {
    "tiny-agnostic": dataclasses.replace(PRESETS["tiny"], agnostic=True, sight=True, epochs=4),
    "adapt-quick": dataclasses.replace(PRESETS["adapt"], recover=0, threads=1),
}


def preset_of(name: str) -> str | Preset:
    """What ``routelm.train`` is given for a preset name of the run: a :data:`QUICK_PRESETS` preset, or
    the name of one of :data:`ctmap.routelm.model.PRESETS`."""
    return QUICK_PRESETS.get(name, name)


@dataclass(frozen=True)
class UnseenArea:
    """An area the full route model never trained on (``ctmap reproduce``'s step 7).

    ``key`` names its directory ``<out>/unseen/<key>``; ``source`` holds the keywords of
    :func:`ctmap.twin.build.build_twin` that say where the twin comes from and how large it is
    (``{"osm_scenario": S}`` stands for ``osm=`` the scenario's bundled extract, so the four-BS default
    rule places the base stations); ``rays``/``max_depth``/``convergence`` the ray tracing
    (convergence: the build's denser check run, or none). ``twin_dir`` instead: an existing twin
    directory, used as it is (tests pass a small synthetic twin this way)."""

    key: str
    source: dict = field(default_factory=dict)
    rays: int = 5_000_000
    max_depth: int = 5
    convergence: bool = True
    twin_dir: Path | None = None


#: the unseen areas by name: the densest 700 m x 600 m window of the town extract pyrosm ships as
#: test.osm.pbf (Karhula, Kotka), and Sionna RT's bundled scene of the Place de l'Etoile (Paris)
UNSEEN_AREAS = {
    "town": UnseenArea("town", {"osm_scenario": "town", "size_m": (700.0, 600.0)}),
    "etoile": UnseenArea("etoile", {"sionna_scene": "etoile"}),
}
#: --quick: a smaller window of the town, two BS and fewer rays (the run's five-minute budget)
QUICK_UNSEEN = UnseenArea("town", {"osm_scenario": "town", "size_m": (350.0, 300.0), "n_bs": 2}, rays=1_000_000,
                          max_depth=4, convergence=False)


def unseen_area(spec, quick: bool = False) -> UnseenArea:
    """An :class:`UnseenArea` from a name of :data:`UNSEEN_AREAS` (``town`` is :data:`QUICK_UNSEEN` in
    quick mode), a twin directory, or an UnseenArea; InvalidQuery for anything else."""
    if isinstance(spec, UnseenArea):
        return spec
    if quick and spec == "town":
        return QUICK_UNSEEN
    if str(spec) in UNSEEN_AREAS:
        return UNSEEN_AREAS[str(spec)]
    path = Path(spec)
    if (path / "twin.json").is_file():
        key = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in path.resolve().name) or "twin"
        return UnseenArea(key, twin_dir=path)
    raise InvalidQuery(f"unknown unseen area '{spec}': name one of {', '.join(UNSEEN_AREAS)} or give a twin "
                       "directory (one holding twin.json)")


@dataclass
class ReproduceConfig:
    """Sizes of one reproduction run. The route models are map-agnostic (preset ``agnostic``, all three
    variants alike), so that the full one can be scored on unseen areas. ``quick`` is the same pipeline,
    smaller (a twin with fewer rays and no convergence check, 120 dataset pairs, three tiny agnostic
    models trained at once in three one-thread processes on the 2 cores, 3 scored queries, rows
    predicted on 2 workers, a 3 s decoding cap; one unseen area, a small window of the town, with 60
    pairs and 3 queries), meant to finish within 5 minutes on this 2-core machine from a fresh twin
    build (docs/RESULTS.md has the measurement)."""

    out: Path
    quick: bool = False
    seed: int = 0
    twin_dir: Path | None = None
    random_pairs: int = 1000
    dataset_pairs: int = 1000
    model_preset: str = "agnostic"  # a name of routelm's PRESETS or of QUICK_PRESETS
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
    # step 7, the full model on areas it never trained on (UnseenArea, from unseen_area()): zero-shot and
    # adapted (train(init_model=) with unseen_preset) on a dataset of unseen_pairs pairs (source split)
    # per area, scored with constrained A* on the first unseen_queries test queries (None: all) with a
    # cap of unseen_time_limit_s per query
    unseen_areas: tuple = (UNSEEN_AREAS["town"], UNSEEN_AREAS["etoile"])
    unseen_pairs: int = 200
    unseen_queries: int | None = None
    unseen_preset: str = "adapt"
    unseen_time_limit_s: float = 20.0
    # step 8: the full variant trained again with these seeds and scored with Table I's main rows; and
    # trained on a dataset split by region (the north-east quadrant held out), scored likewise
    extra_seeds: tuple = (1, 2)
    region_split: bool = True

    @property
    def general(self) -> bool:
        """Whether step 8 has anything to do (extra seeds or the region split)."""
        return bool(self.extra_seeds or self.region_split)

    @classmethod
    def make(cls, out, quick=False, seed=0, twin_dir=None) -> "ReproduceConfig":
        if quick:
            return cls(Path(out), True, seed, Path(twin_dir) if twin_dir else None, random_pairs=200,
                       dataset_pairs=120, latency_queries=30, model_queries=3,
                       ablation_constrained=False, beam=1, samples=4, untuned_constrained=False,
                       decode_time_limit_s=3.0, workers=2, train_workers=3, model_preset="tiny-agnostic",
                       unseen_areas=(QUICK_UNSEEN,), unseen_pairs=60, unseen_queries=3, unseen_preset="adapt-quick",
                       unseen_time_limit_s=3.0, extra_seeds=(), region_split=False)
        return cls(Path(out), False, seed, Path(twin_dir) if twin_dir else None)


def _progress(msg: str) -> None:
    print(f"[reproduce {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)
