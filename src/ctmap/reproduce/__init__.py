"""``ctmap reproduce``: the paper's experiments on the default twin, as one report.

Steps (each writes its numbers into ``results.json`` and its text into ``report.md``):

1. the twin (cached when present): study-area figure and RSS heat map (paper Figs. 2-3);
2. three named source-destination pairs (red, orange, purple) chosen to cross shadowed areas, routed
   by the strongest-signal objective and by shortest distance (paper Figs. 4-5, Table V);
3. connectivity-aware vs shortest routes over many random pairs, as distributions;
4. the dataset, the route model's training, Table I and the three ablations;
5. a live-update scenario (one BS off, an obstacle dropped) with the three routes re-planned;
6. timing: per-query latency per objective and the twin's build time;
7. the full route model of step 4 on areas it never trained on (a window of another town, a Sionna
   scene), zero-shot and after a short adaptation to each;
8. the full model over more training seeds (mean and sd of Table I's main rows) and trained on a
   region split (a held-out quadrant), full mode only by default.

Every number in ``report.md`` is formatted from ``results.json`` through :class:`Report`, so the two
cannot disagree; the test suite checks it.

The package: :mod:`.config` (settings, presets, the paper's numbers), :mod:`.steps` (steps 1-3, 5, 6),
:mod:`.steps_model` (step 4: Table I and the ablations), :mod:`.steps_unseen` (step 7: unseen areas), :mod:`.steps_general` (step 8: seeds, region split),
:mod:`.figures` (every plot),
:mod:`.report` (``report.md``) and :mod:`.run` (the driver :func:`reproduce`).
"""

from .config import (PAIR_COLOURS, PAIR_NAMES, PAPER, QUICK_RAYS_PER_BS, QUICK_UNSEEN, STRONG, UNSEEN_AREAS,
                     ReproduceConfig, UnseenArea, unseen_area)
from .report import Report, lookup, write_report
from .run import reproduce
from .steps import choose_named_pairs, random_walkable_pairs, step_gains, step_pairs, step_timing, step_twin, step_update
from .steps_model import TABLE1_BUILTINS, step_model
from .steps_unseen import step_unseen

__all__ = ["reproduce", "ReproduceConfig", "Report", "lookup", "write_report", "PAPER", "PAIR_NAMES", "PAIR_COLOURS",
           "QUICK_RAYS_PER_BS", "STRONG", "TABLE1_BUILTINS", "step_twin", "step_pairs", "step_gains", "step_model",
           "step_update", "step_timing", "step_unseen", "random_walkable_pairs", "choose_named_pairs", "UNSEEN_AREAS",
           "QUICK_UNSEEN", "UnseenArea", "unseen_area"]
