"""``ctmap reproduce``: the paper's experiments in one command."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import guard


def register(app: typer.Typer) -> None:
    @app.command("reproduce")
    @guard
    def reproduce_cmd(
        out: Path = typer.Option(..., "--out", help="Output directory for report.md, results.json and the PNG figures."),
        quick: bool = typer.Option(False, "--quick", help="The same pipeline, smaller: fewer rays and pairs, three tiny agnostic models trained side by side, 3 scored queries, one small unseen area: under 5 minutes on 2 cores."),
        seed: int = typer.Option(0, "--seed", help="Seed of every random choice (pairs, dataset split, model init)."),
        twin: Optional[Path] = typer.Option(None, "--twin", help="Use this twin directory instead of building/caching OUT/twin."),
        steps: Optional[str] = typer.Option(None, "--steps", help="Comma-separated subset of: pairs,gains,model,update,timing,unseen,general (unseen needs the full model of step model, run now or before into the same --out; general needs step model in the same run)."),
        model_queries: Optional[int] = typer.Option(None, "--model-queries", help="Score the route model on the first N test queries (default: all in full mode, 3 with --quick)."),
        beam: Optional[int] = typer.Option(None, "--beam", help="Constrained-decoding beam width (1 = greedy with back-up)."),
        decode_limit: Optional[float] = typer.Option(None, "--decode-limit", help="Cap of constrained decoding per query, seconds (an unfinished route counts as a failure)."),
        workers: Optional[int] = typer.Option(None, "--workers", help="Processes predicting the route-model rows in parallel."),
        samples: Optional[int] = typer.Option(None, "--samples", help="Routes drawn from the model for the rows that answer with the cheapest by J of the A* route and the draws, and of the draws alone (0: no such rows)."),
        allow_capped: bool = typer.Option(False, "--allow-capped", help="Score route models whose training stopped on its wall-clock safety cap (refused by default)."),
        seeds: Optional[int] = typer.Option(None, "--seeds", help="Training seeds of the full route model for step general's rows (the run's seed and the next ones): mean and sd per row (default 3; 1 with --quick: none added)."),
        region: Optional[bool] = typer.Option(None, "--region/--no-region", help="Step general also trains and scores the full model on the region split (the north-east quadrant held out; default: on, off with --quick)."),
        unseen: Optional[str] = typer.Option(None, "--unseen", help="Comma-separated unseen areas of step unseen: town (the densest 700 x 600 m window of pyrosm's test.osm.pbf; a smaller one with --quick), etoile (Sionna's bundled scene), or twin directories (default: town,etoile; town with --quick)."),
    ) -> None:
        """Reproduce the paper: twin, named routes, gains, dataset + route model (Table I, ablations), live update, timing, the route model on unseen areas, over more training seeds and on the region split."""
        from ...reproduce import reproduce  # lazy: every stage, numba included (seconds at import)

        reproduce(out, quick=quick, seed=seed, twin_dir=twin,
                  steps=[s.strip() for s in steps.split(",")] if steps else None, model_queries=model_queries,
                  beam=beam, decode_limit_s=decode_limit, workers=workers, samples=samples,
                  allow_capped=allow_capped, unseen=[a.strip() for a in unseen.split(",")] if unseen else None,
                  seeds=seeds, region=region)
        typer.echo(f"Report written to {out / 'report.md'} (numbers in {out / 'results.json'})")
