"""``report.md``: :class:`Report` (every number looked up in ``results``, never typed in), the dotted
:func:`lookup`, and :func:`write_report` with one section writer per step (``_report_*``).
"""

from __future__ import annotations

import numpy as np

from .config import PAPER, ReproduceConfig


def lookup(results: dict, path: str):
    """Value at a dotted path of ``results`` (list items by index: ``rows.0.coverage``)."""
    cur = results
    for part in path.split("."):
        cur = cur[int(part)] if isinstance(cur, list) else cur[part]
    return cur


class Report:
    """Builds ``report.md`` whose every number is looked up in ``results`` (never typed in)."""

    def __init__(self, results: dict):
        self.results = results
        self.lines: list[str] = []

    def v(self, path: str, digits: int = 1) -> str:
        """Format the number at ``path`` with ``digits`` decimals."""
        value = lookup(self.results, path)
        if value is None:
            return "n/a"
        if isinstance(value, (int, np.integer)) and digits == 0:
            return str(int(value))
        return f"{float(value):.{digits}f}"

    def add(self, text: str = "") -> None:
        self.lines.append(text)

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        self.add("| " + " | ".join(header) + " |")
        self.add("|" + "|".join("---" for _ in header) + "|")
        for r in rows:
            self.add("| " + " | ".join(r) + " |")
        self.add()

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


def write_report(cfg: ReproduceConfig, results: dict) -> str:
    """The text of ``report.md`` for ``results`` (a section for each step present in it)."""
    r = Report(results)
    r.add("# CTMap reproduction report")
    r.add()
    r.add(f"Run: {'quick' if cfg.quick else 'full'} mode, seed {r.v('run.seed', 0)}, total time "
          f"{r.v('run.total_s', 1)} s on {results['run']['machine']}.")
    r.add()
    r.add("```")
    r.add(results["run"]["command"])
    r.add("```")
    r.add()
    r.add("## 1. The digital twin (paper Figs. 2-3)")
    r.add()
    r.add(f"Area: {r.v('twin.nx', 0)} x {r.v('twin.ny', 0)} cells of {r.v('twin.cell_size_m', 1)} m, "
          f"{r.v('twin.n_buildings', 0)} buildings, {r.v('twin.n_bs', 0)} base stations at {r.v('twin.frequency_ghz', 2)} GHz. Walkable: "
          f"{r.v('twin.walkable_pct', 1)} % of cells; a ray reached {r.v('twin.coverage_raw_pct', 1)} % of walkable "
          f"cells ({r.v('twin.coverage_pct', 1)} % after the documented local averaging); "
          + (f"mean noise against a denser run {r.v('twin.noise_db', 2)} dB" if lookup(results, "twin.noise_db") is not None
             else "no convergence check (a denser run) in this build")
          + "; built in "
          f"{r.v('twin.build_time_s', 1)} s.")
    r.add()
    r.add("![study area](study_area.png)")
    r.add()
    r.add("![RSS heat map](heatmap.png)")
    r.add()
    if "pairs" in results:
        _report_pairs(r, results)
    if "gains" in results:
        _report_gains(r, results)
    if "model" in results:
        _report_model(r, results)
    if "update" in results:
        _report_update(r, results)
    if "timing" in results:
        _report_timing(r, results)
    if "unseen" in results:
        _report_unseen(r, results)
    if "general" in results:
        _report_general(r, results)
    elif "model" in results:
        r.add("## 8. The route model over training seeds and on the region split")
        r.add()
        r.add("Not run: this run trained one seed and no region split (quick mode's default; `--seeds N` and "
              "`--region` add them).")
        r.add()
    return r.text()


def _report_pairs(r: Report, results: dict) -> None:
    r.add("## 2. Three named routes (paper Figs. 4-5, Table V)")
    r.add()
    rows = []
    for i, p in enumerate(results["pairs"]):
        k = f"pairs.{i}"
        rows.append([p["name"],
                     f"({r.v(k + '.start_m.0', 0)}, {r.v(k + '.start_m.1', 0)}) to ({r.v(k + '.end_m.0', 0)}, {r.v(k + '.end_m.1', 0)})",
                     f"{r.v(k + '.strong.mean_rss_dbm')} ± {r.v(k + '.strong.std_rss_dbm')}",
                     f"{r.v(k + '.shortest.mean_rss_dbm')} ± {r.v(k + '.shortest.std_rss_dbm')}",
                     r.v(k + ".gain_db"),
                     r.v(k + ".cum_ratio", 2),
                     f"{r.v(k + '.strong.length_m', 0)} / {r.v(k + '.shortest.length_m', 0)}"])
    r.table(["pair", "from (m) to (m)", "CTMap RSS (dBm)", "shortest RSS (dBm)", "mean gain (dB)",
             "cum. power ratio", "length strong / shortest (m)"], rows)
    r.add("Paper, Table V (mean ± std, dBm):")
    r.add()
    r.table(["path", "CTMap", "baseline Dijkstra"],
            [[r.v(f"paper.table5.{i}.path", 0), f"{r.v(f'paper.table5.{i}.ctmap_mean')} ± {r.v(f'paper.table5.{i}.ctmap_std')}",
              f"{r.v(f'paper.table5.{i}.baseline_mean')} ± {r.v(f'paper.table5.{i}.baseline_std')}"] for i in range(3)])
    r.add("![routes](routes.png)")
    r.add()
    r.add("![RSS along the routes](profiles.png)")
    r.add()


def _report_gains(r: Report, results: dict) -> None:
    g = "gains"
    r.add(f"## 3. Connectivity-aware vs shortest over {r.v('gains.n_pairs', 0)} random pairs")
    r.add()
    r.table(["quantity", "median", "p90", "max", "paper"], [
        ["cumulative power ratio (x)", r.v(f"{g}.cum_power_ratio.median", 2), r.v(f"{g}.cum_power_ratio.p90", 2),
         r.v(f"{g}.cum_power_ratio.max", 2), f"up to {r.v('paper.claims.cum_rss_ratio_max', 0)}x"],
        ["mean RSS gain (dB)", r.v(f"{g}.mean_rss_gain_db.median"), r.v(f"{g}.mean_rss_gain_db.p90"),
         r.v(f"{g}.mean_rss_gain_db.max"), f"up to {r.v('paper.claims.mean_rss_gain_db_max', 0)} dB"],
        ["worst-case RSS gain (dB)", r.v(f"{g}.min_rss_gain_db.median"), r.v(f"{g}.min_rss_gain_db.p90"),
         r.v(f"{g}.min_rss_gain_db.max"), "-"],
        ["outage share, shortest (%)", r.v(f"{g}.outage_pct_shortest.median"), r.v(f"{g}.outage_pct_shortest.p90"),
         r.v(f"{g}.outage_pct_shortest.max"), "-"],
        ["outage share, strongest-signal (%)", r.v(f"{g}.outage_pct_strong.median"), r.v(f"{g}.outage_pct_strong.p90"),
         r.v(f"{g}.outage_pct_strong.max"), "-"],
        ["extra length (%)", r.v(f"{g}.length_cost_pct.median"), r.v(f"{g}.length_cost_pct.p90"),
         r.v(f"{g}.length_cost_pct.max"), "-"],
    ])
    r.add(f"The strongest-signal route improves the mean RSS on {r.v(f'{g}.share_pairs_gain_pct')} % of pairs.")
    r.add()
    r.add("![gain distributions](gains.png)")
    r.add()


def _report_update(r: Report, results: dict) -> None:
    u = results["update"]
    r.add("## 5. Live update: a base station off, an obstacle dropped")
    r.add()
    r.add(f"Switched off {u['bs_disabled']}, then dropped a metal box of {r.v('update.obstacle_size_m.0', 0)} m x "
          f"{r.v('update.obstacle_size_m.1', 0)} m x {r.v('update.obstacle_size_m.2', 0)} m at "
          f"({r.v('update.obstacle_center_m.0', 0)}, {r.v('update.obstacle_center_m.1', 0)}) m on the red route.")
    r.add()
    r.table(["event", "update (s)", "re-plan 3 routes (s)", "twin version"],
            [[ev["event"]["type"], r.v(f"update.events.{i}.apply_s", 3), r.v(f"update.events.{i}.replan_s", 3),
              r.v(f"update.events.{i}.version", 0)] for i, ev in enumerate(u["events"])])
    r.table(["route", "length before / after (m)", "mean RSS before / after (dBm)", "changed"],
            [[x["name"], f"{r.v(f'update.routes.{i}.before_length_m', 0)} / {r.v(f'update.routes.{i}.after_length_m', 0)}",
              f"{r.v(f'update.routes.{i}.before_mean_rss_dbm')} / {r.v(f'update.routes.{i}.after_mean_rss_dbm')}",
              "yes" if x["changed"] else "no"] for i, x in enumerate(u["routes"])])
    r.add("![before and after the update](update.png)")
    r.add()


def _report_timing(r: Report, results: dict) -> None:
    r.add("## 6. Timing")
    r.add()
    r.table(["objective", "p50 (ms)", "p95 (ms)"],
            [[obj, r.v(f"timing.latency.{obj}.p50_ms", 2), r.v(f"timing.latency.{obj}.p95_ms", 2)]
             for obj in results["timing"]["latency"]])
    r.add(f"Twin build: {r.v('timing.twin_build_s', 1)} s; routing preprocessing (landmark bounds, "
          f"bottleneck tree) {r.v('twin.routing_prepare_s', 1)} s. The paper reports below "
          f"{r.v('paper.claims.query_time_s', 1)} s per query on the same area size.")
    r.add()


def _words(value) -> str:
    """A tuning value as text: numbers with ``:g``, lists joined by commas, words as they are."""
    if isinstance(value, (list, tuple)):
        return ", ".join(_words(v) for v in value)
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


def _ci(r: Report, path: str, digits: int = 1) -> str:
    """A ``[lo, hi]`` interval of ``results`` as text ("n/a" when undefined)."""
    return "n/a" if lookup(r.results, path) is None else f"[{r.v(path + '.0', digits)}, {r.v(path + '.1', digits)}]"


def _report_model(r: Report, results: dict) -> None:
    m = results["model"]
    r.add("## 4. Route language model: Table I and ablations")
    r.add()
    rule = (m.get("split") or {}).get("rule", "pair")
    r.add(f"Dataset: {r.v('model.dataset_pairs', 0)} pairs ({r.v('model.split_pct.0', 0)}/{r.v('model.split_pct.1', 0)}/"
          f"{r.v('model.split_pct.2', 0)} % train/validation/test, split by {rule}"
          + (f": test sources at least {m['split']['min_separation_m']:g} m from every training source"
             if rule == "source" else "") + f"), built in {r.v('model.dataset_time_s', 1)} s; "
          f"models scored on {r.v('model.n_test', 0)} of the {r.v('model.n_test_split', 0)} test queries; "
          f"{m['preset']} preset, trained in {r.v('model.training.full.seconds', 0)} s (loss "
          f"{r.v('model.training.full.first_loss', 2)} to {r.v('model.training.full.final_loss', 3)}).")
    r.add()
    r.add("Every model row reads the model step by step (decoding context `step`): before each move, the query "
          "and the current waypoint only, as in training (Markov attention: each waypoint reads the query and itself).")
    if m.get("decode_time_limit_s"):
        r.add()
        r.add(f"Constrained decoding was capped at {r.v('model.decode_time_limit_s', 0)} s per query (beam "
              f"{r.v('model.beam', 0)}); a route unfinished by then counts as a failure (wrong_endpoints).")
    if m.get("astar"):
        r.add()
        greedy = ", then ".join(f"{k:g}" for k in m.get("astar_passes", [0.0]) if k > 0) or "none"
        r.add("The row 'A* (most likely route)' decodes with `--search astar` instead of the beam: the model reads "
              "each waypoint alone (Markov attention), so a route's log-probability is a sum of move costs and its "
              "most likely route is a shortest path over the map's cells, found by greedy A* passes (heuristic "
              f"{greedy} nats per cell to go: a route within seconds) and then an exact one (Dijkstra) within the "
              "same cap; the answer is the exact route when it finishes in time, else the last greedy pass's. The "
              "model's probabilities alone choose; no planner cost enters.")
    if m.get("astar"):
        r.add()
        r.add("Each A* prediction records which pass answered (`astar_pass`: exact, greedy with its weight, or "
              "unfinished); the column 'exact share' is the share of a row's queries answered by the exact pass, "
              "the only one that returns the model's most likely route (a greedy pass's straight-line weight is "
              "not admissible). For the row with draws it is the share of its A* candidates that were exact.")
    if m.get("samples"):
        r.add()
        first = "A*" if m.get("astar") else "beam"
        r.add(f"Two rows are selected by the scoring objective J itself: '{first} + {r.v('model.samples', 0)} draws, "
              f"best by J' answers each query with the cheapest, under the query's objective, of the {first} route "
              f"and {r.v('model.samples', 0)} routes drawn from the model (temperature 1, the same constraints, within "
              f"the same cap per query), and '{r.v('model.samples', 0)} draws only, best by J' with the cheapest of "
              f"the same draws alone: what the draws add, and what the {first} route adds to them. The model writes "
              "every candidate and no planner enters, but J is the metric the harness scores, so these rows are an "
              "oracle choice among the model's routes, not the model's own answer.")
    if m.get("revisits"):
        r.add()
        r.add("Invalid answers that come back to one of their own waypoints (a walk in a loop; counted whatever their "
              "first failing check, usually wrong_endpoints, since the walk never arrives): "
              + "; ".join(f"{label} {k} of {r.v('model.n_test', 0)}" for label, k in m["revisits"].items()) + ".")
    if m.get("unfamiliar_limit_s"):
        r.add()
        r.add(f"Rows that read a model off its training (the untuned model; the system prompt dropped at "
              f"inference) were capped at {r.v('model.unfamiliar_limit_s', 0)} s per query: such a policy wanders "
              "until its cap or its length budget.")
    r.add()
    if m.get("capped_models"):
        r.add("**Scored with --allow-capped**: the training of " + ", ".join(f"'{v}'" for v in m["capped_models"])
              + " stopped on its wall-clock safety cap before the preset's last step, so those rows are not the "
              "preset's model.")
        r.add()
    r.add(f"CI: {r.v('model.ci.level_pct', 0)} % percentile-bootstrap intervals over the n scored queries "
          f"({r.v('model.ci.resamples', 0)} resamples). Exact share: see above (A* rows only).")
    r.add()
    rows = []
    for i, row in enumerate(m["table1"]):
        k = f"model.table1.{i}"
        rows.append([row["model"], r.v(k + ".coverage"), _ci(r, k + ".coverage_ci95"), r.v(k + ".optimality"),
                     r.v(k + ".success"), _ci(r, k + ".success_ci95"), r.v(k + ".edit_distance", 2),
                     r.v(k + ".frechet_m", 1), r.v(k + ".n", 0), r.v(k + ".exact_share", 2)])
    for i, row in enumerate(PAPER["table1"]):
        k = f"paper.table1.{i}"
        rows.append([row["model"], r.v(k + ".coverage"), "-", r.v(k + ".optimality"), r.v(k + ".success"), "-",
                     r.v(k + ".edit_distance", 2), "-", "-", "-"])
    r.table(["model", "coverage (%)", "CI", "optimality (%)", "success (%)", "CI", "edit distance",
             "Fréchet (m)", "n", "exact share"], rows)
    r.add("The paper's rows are not like for like: its model writes free text without seeing the map (our "
          "'free decoding' row is that setting; the constrained rows see the twin and cannot leave it), and its "
          f"coverage is not ours: its ablations reach {r.v('paper.table2_instruction.without.coverage')} and "
          f"{r.v('paper.table3_signal.signal.coverage')} %, so it is not a mean of per-query ratios J*/J capped at "
          "one, as here (a route cheaper than the oracle's counts as one, never more).")
    r.add()
    if m.get("ablations"):
        rows = []
        for i, row in enumerate(m["ablations"]):
            k = f"model.ablations.{i}"
            rows.append([row["study"], row["model"], r.v(k + ".coverage"), _ci(r, k + ".coverage_ci95"),
                         r.v(k + ".success"), r.v(k + ".edit_distance", 2), r.v(k + ".n", 0)])
        r.table(["ablation", "variant", "coverage (%)", "CI", "success (%)", "edit distance", "n"], rows)
        r.add(f"Paper: instruction tuning with/without {r.v('paper.table2_instruction.with.coverage')} / "
              f"{r.v('paper.table2_instruction.without.coverage')} coverage, {r.v('paper.table2_instruction.with.success')} / "
              f"{r.v('paper.table2_instruction.without.success')} % success; signal encoding vs shortest only "
              f"{r.v('paper.table3_signal.signal.coverage')} / {r.v('paper.table3_signal.shortest_only.coverage')} coverage; "
              f"system prompt full / none {r.v('paper.table4_prompt.full.success')} / "
              f"{r.v('paper.table4_prompt.no_system_prompt.success')} % success.")
        r.add()
    if m.get("tuning"):
        r.add("What each decoding constant, cap and preset was chosen on (`model.tuning`; 'test': chosen "
              "before the validation split existed, on test queries of the former split by pair, so the rows "
              "above are not free of it; 'none': set by hand, not from scores):")
        r.add()
        r.table(["constant", "value", "chosen on", "how"],
                [[t["constant"], _words(t["value"]), t["chosen_on"], t["how"]] for t in m["tuning"]])
    for fig in m.get("figures", []):
        r.add(f"![{fig}]({fig})")
        r.add()


def _report_unseen(r: Report, results: dict) -> None:
    u = results["unseen"]
    r.add("## 7. The route model on unseen areas, zero-shot and adapted")
    r.add()
    cap = (f"capped at {r.v('unseen.decode_time_limit_s', 0)} s per query (an unfinished route is a failure)"
           if u.get("decode_time_limit_s") else "with no cap per query")
    r.add(f"The full model of section 4 ({u['model_preset']} preset, map-agnostic), trained on "
          f"{u['trained_on']} only, scored on areas it never saw during that training: zero-shot (no retraining), "
          f"and again after adapting it to each area ({u['adapt_preset']} preset: the model's weights, trained "
          "further on the area's own training split; its test queries stay unseen). Each area has its own "
          f"dataset of {r.v('unseen.pairs', 0)} pairs, split by source like the main one; the two model rows "
          f"decode with {u['decoding']} {cap}, and every row is scored on the same first test queries of its "
          "area, the oracle, the shortest route and the paper's Algorithm 1 for reference. CI: "
          f"{r.v('unseen.ci.level_pct', 0)} % percentile-bootstrap intervals over the n queries "
          f"({r.v('unseen.ci.resamples', 0)} resamples).")
    r.add()
    rows = []
    for i, a in enumerate(u["areas"]):
        k = f"unseen.areas.{i}"
        r.add(f"- {a['area']}: {r.v(k + '.nx', 0)} x {r.v(k + '.ny', 0)} cells of {r.v(k + '.cell_size_m', 1)} m, "
              f"{r.v(k + '.n_bs', 0)} base stations, twin built in {r.v(k + '.build_time_s', 1)} s"
              + (" (found on disk)" if a["cached"] else "") + f"; {r.v(k + '.n_train', 0)} training / "
              f"{r.v(k + '.n_test_split', 0)} test pairs of {r.v(k + '.n_pairs', 0)}; adaptation "
              f"{r.v(k + '.adaptation.steps', 0)} steps in {r.v(k + '.adaptation.seconds', 0)} s (loss "
              f"{r.v(k + '.adaptation.first_loss', 2)} to {r.v(k + '.adaptation.final_loss', 3)})"
              + (", **stopped on its safety cap**" if a["adaptation"]["capped"] else "") + ".")
        for j, row in enumerate(a["rows"]):
            q = f"{k}.rows.{j}"
            rows.append([a["area"], row["model"], r.v(q + ".coverage"), _ci(r, q + ".coverage_ci95"),
                         r.v(q + ".success"), _ci(r, q + ".success_ci95"), r.v(q + ".optimality"),
                         r.v(q + ".edit_distance", 2), r.v(q + ".n", 0), r.v(q + ".exact_share", 2)])
    r.add()
    r.table(["area", "row", "coverage (%)", "CI", "success (%)", "CI", "optimality (%)", "edit distance", "n",
             "exact share"], rows)


def _report_general(r: Report, results: dict) -> None:
    g = results["general"]
    r.add("## 8. The route model over training seeds and on the region split")
    r.add()
    if g.get("seeds"):
        seeds = next(iter(g["seeds"].values()))["seeds"]
        r.add(f"The full model trained {len(seeds)} times, seeds " + ", ".join(str(s) for s in seeds)
              + f" (the same dataset and preset; the seed sets initialisation, batching and the held-out records), "
              f"each scored on the same {r.v('model.n_test', 0)} test queries of step 4. Mean and sample standard "
              "deviation over the seeds:")
        r.add()
        rows = []
        for label in g["seeds"]:
            p = f"general.seeds.{label}"
            per = lambda key, nd: " / ".join(r.v(f"{p}.{key}.{i}", nd) for i in range(len(seeds)))
            rows.append([label, per("coverage", 1), f"{r.v(p + '.coverage_mean', 1)} ± {r.v(p + '.coverage_sd', 1)}",
                         per("success", 1), f"{r.v(p + '.success_mean', 1)} ± {r.v(p + '.success_sd', 1)}"])
        r.table(["Row", "Coverage (%) per seed", "mean ± sd", "Success (%) per seed", "mean ± sd"], rows)
    if g.get("region"):
        box = g["region"]["split"].get("region_box_m")
        r.add("Split by region: a held-out box" + (" (x " + r.v("general.region.split.region_box_m.0", 0) + "-"
              + r.v("general.region.split.region_box_m.2", 0) + " m, y " + r.v("general.region.split.region_box_m.1", 0)
              + "-" + r.v("general.region.split.region_box_m.3", 0) + " m)" if box else "")
              + " holds both ends of every test pair and no training endpoint; the full model trained on this "
              f"split's training side, scored on {r.v('general.region.n_test', 0)} of its test queries:")
        r.add()
        rows = []
        for i, row in enumerate(g["region"]["rows"]):
            p = f"general.region.rows.{i}"
            rows.append([row["model"], r.v(p + ".coverage", 1), _ci(r, p + ".coverage_ci95"), r.v(p + ".success", 1),
                         _ci(r, p + ".success_ci95"), r.v(p + ".n", 0), r.v(p + ".exact_share", 2)])
        r.table(["Row", "Coverage (%)", "95 % CI", "Success (%)", "95 % CI", "n", "exact share"], rows)
