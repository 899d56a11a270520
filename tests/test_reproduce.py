"""The quick reproduction: report structure, and every number in report.md comes from results.json."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from ctmap.reproduce import Report, lookup

NUM = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?![\w])")
# references to the paper's own numbering and units-in-names are not results
LABEL = re.compile(r"(Figs?\.|Tables?|Table|Eq\.|step|Section|paper's|GPT-4o?|GPT-4o-mini|TR|\d+ x \d+ cells)\s*[\dIVX]+(?:[-–, and]+[\dIVX]+)*")


def numbers_in(results):
    """Every formatted rendering (0-3 decimals) of every number in results."""
    out = set()

    def walk(v):
        if isinstance(v, dict):
            for x in v.values():
                walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)
        elif isinstance(v, bool) or v is None:
            return
        elif isinstance(v, (int, float)):
            for d in range(4):
                out.add(f"{float(v):.{d}f}")
            if float(v).is_integer():
                out.add(str(int(v)))

    walk(results)
    return out


def report_numbers(text):
    body = re.sub(r"```.*?```", "", text, flags=re.S)  # commands
    body = re.sub(r"!\[[^\]]*\]\([^)]*\)", "", body)  # figure links
    body = re.sub(r"^#+ \d+\.", "", body, flags=re.M)  # section numbers
    body = LABEL.sub("", body)
    body = re.sub(r"GPT-4o-mini|GPT-4|3GPP|38\.901|Table [IVX]+", "", body)
    return NUM.findall(body)


def test_report_lookup_refuses_missing_numbers():
    r = Report({"a": {"b": [1.234, 2]}})
    assert r.v("a.b.0", 2) == "1.23"
    assert lookup({"a": [5]}, "a.0") == 5
    with pytest.raises(KeyError):
        r.v("a.c")


def test_checker_catches_a_typed_in_number():
    results = {"x": 1.5}
    assert set(report_numbers("value 1.5 dB")) <= numbers_in(results)
    assert not set(report_numbers("value 1.7 dB")) <= numbers_in(results)


UNSEEN = "other-town"  # the unseen area of the quick run: a small synthetic twin of another layout


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory, small_twin_dir, other_twin):
    """One quick reproduction on the small twin, its unseen area a small synthetic twin: (output
    directory, returned results)."""
    from ctmap.reproduce import reproduce

    area = other_twin.copy()
    area.manifest["name"] = UNSEEN
    area_dir = area.save(tmp_path_factory.mktemp("quick_area") / "twin")
    out = tmp_path_factory.mktemp("quick") / "R"
    return out, reproduce(out, quick=True, seed=0, twin_dir=small_twin_dir, unseen=[str(area_dir)], seeds=2,
                          region=True)


@pytest.mark.raytrace
def test_quick_reproduction(quick_run):
    out, results = quick_run
    text = (out / "report.md").read_text()
    saved = json.loads((out / "results.json").read_text())
    for heading in ("## 1. The digital twin", "## 2. Three named routes", "## 3. Connectivity-aware vs shortest",
                    "## 4. Route language model", "## 5. Live update", "## 6. Timing",
                    "## 7. The route model on unseen areas"):
        assert heading in text
    for fig in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (out / fig).is_file(), f"figure {fig} referenced but not written"
    allowed = numbers_in(saved)
    stray = [n for n in report_numbers(text) if n not in allowed]
    assert not stray, f"numbers in report.md not found in results.json: {stray[:20]}"
    g = saved["gains"]
    assert g["n_pairs"] > 0 and g["length_cost_pct"]["min"] >= -1e-6  # never shorter than the shortest route
    assert results["run"]["seed"] == 0
    # every route-model row's predictions, one line per scored query, the same queries in each
    files = sorted((out / "predictions").glob("*.jsonl"))
    assert len(files) == len(saved["model"]["predict_time_s"]) and any("_A_" in f.name for f in files)
    ids = [[json.loads(line)["id"] for line in f.read_text().splitlines()] for f in files]
    assert len(ids[0]) == saved["model"]["n_test"] and all(i == ids[0] for i in ids)
    assert not any(json.loads((out / "models" / v / "run.json").read_text())["stopped_on_time"]
                   for v in saved["model"]["training"])
    m = saved["model"]
    assert m["capped_models"] == [] and all(t["steps"] == t["steps_planned"] and not t["capped"]
                                            for t in m["training"].values())
    assert {t["chosen_on"] for t in m["tuning"]} <= {"test", "validation", "none"}
    _check_model_rows(saved, out)


def _check_model_rows(saved, out):
    """The contract of results.json's ``model_rows`` (issue 21), the A* rows' exact share from their
    predictions, and the draws-only row beside A* + draws (both chosen by J; never better uncapped)."""
    m = saved["model"]
    keys = {"model", "decoding", "split", "area", "seed", "n", "coverage", "coverage_ci95", "success", "success_ci95",
            "optimality", "edit_distance", "exact_share"}
    assert saved["model_rows"] and all(keys <= set(r) for r in saved["model_rows"])
    area = json.loads((Path(saved["twin"]["dir"]) / "twin.json").read_text())["name"]
    rows = [r for r in saved["model_rows"] if r["area"] == area and r["seed"] == 0 and r["split"] != "region"]
    unseen = [r for r in saved["model_rows"] if r["area"] != area]  # step 7's (tests/test_reproduce_unseen.py)
    assert {r["area"] for r in unseen} == {UNSEEN} and {r["model"] for r in unseen} >= {"full", f"full, adapted to {UNSEEN}"}
    assert all(r["n"] == saved["unseen"]["areas"][0]["n_test"] for r in unseen)
    labels = [r["model"] for r in m["table1"]] + [r["model"] for r in m["ablations"]
                                                  if not r["model"].startswith("full model")]  # a Table I row again
    assert {r["label"] for r in rows} == set(labels)
    for r in rows:
        assert r["split"] == m["split"]["rule"] and r["seed"] == 0 and r["n"] == m["n_test"]
        assert r["area"] == area
        lo, hi = r["coverage_ci95"]
        assert lo - 1e-9 <= r["coverage"] <= hi + 1e-9 and r["success_ci95"][0] <= r["success"] <= r["success_ci95"][1]
        assert (r["exact_share"] is not None) == ("A*" in r["decoding"])
    by_label = {r["label"]: r for r in rows}
    n_draws = m["samples"]
    both = by_label[f"route model, constrained, A* + {n_draws} draws, best by J"]
    alone = by_label[f"route model, constrained, {n_draws} draws only, best by J"]
    astar = by_label["route model, constrained, A* (most likely route)"]
    assert both["decoding"] == f"constrained A* + {n_draws} draws, best by J" and alone["exact_share"] is None
    assert astar["model"] == "full" and by_label["shortest route"]["decoding"] == "builtin"
    preds = {f.stem: [json.loads(line) for line in f.read_text().splitlines()] for f in (out / "predictions").glob("*.jsonl")}
    a_preds = next(p for k, p in preds.items() if k.endswith("A___most_likely_route"))
    assert astar["exact_share"] == sum(p["astar_pass"] == "exact" for p in a_preds) / len(a_preds)
    capped = [k for k, p in preds.items() if "draws" in k and any(x.get("capped") for x in p)]
    if not capped:  # the same draws in both rows: the one that also holds the A* route never covers less
        assert alone["coverage"] <= both["coverage"] + 1e-9


@pytest.mark.raytrace
def test_step_general_seeds_and_region_split(quick_run):
    """Step 8 (asked for with seeds=2, region=True): the main rows of a second training seed, their mean
    and sd over both seeds against numpy, and the rows of a model trained on the region split, scored on
    test pairs whose both ends lie in the held-out box."""
    from ctmap.fileio import read_jsonl

    out, _ = quick_run
    saved = json.loads((out / "results.json").read_text())
    g, m = saved["general"], saved["model"]
    assert "## 8. The route model over training seeds and on the region split" in (out / "report.md").read_text()
    main = [r["model"] for r in m["table1"] if r["model"] in {
        "route model, free decoding", "route model, constrained decoding",
        "route model, constrained, A* (most likely route)", "route model, waypoints + planner"}]
    assert len(main) == 4 and list(g["seeds"]) == main
    rows = saved["model_rows"]
    for label in main:
        first = next(r for r in rows if r["label"] == label and r["seed"] == 0 and r["split"] == m["split"]["rule"])
        second = next(r for r in rows if r["label"] == f"{label} [seed 1]")
        assert second["seed"] == 1 and second["model"] == "full" and second["n"] == m["n_test"]
        s = g["seeds"][label]
        assert s["seeds"] == [0, 1] and s["coverage"] == [first["coverage"], second["coverage"]]
        assert np.isclose(s["coverage_mean"], np.mean(s["coverage"]))
        assert np.isclose(s["coverage_sd"], np.std(s["coverage"], ddof=1))
    assert json.loads((out / "models" / "full-seed1" / "run.json").read_text())["seed"] == 1
    region = [r for r in rows if r["split"] == "region"]
    assert {r["label"] for r in region} >= {f"{label} [region split]" for label in main} | {"shortest route"}
    assert all(r["n"] == g["region"]["n_test"] for r in region)
    x0, y0, x1, y1 = g["region"]["split"]["region_box_m"]
    cell = saved["twin"]["cell_size_m"]
    for rec in read_jsonl(out / "dataset-region" / "test.jsonl"):
        for x, y in (rec["meta"]["start"], rec["meta"]["end"]):
            assert x0 <= (x + 0.5) * cell <= x1 and y0 <= (y + 0.5) * cell <= y1


@pytest.mark.slow
@pytest.mark.raytrace
def test_quick_reproduction_reruns_the_same_in_one_process(quick_run, tmp_path, small_twin_dir):
    """Same seeds, same numbers (the twin is cached, so no ray-tracing tolerance enters); the rerun
    predicts the route-model rows in this process: the same rows as the first run's two worker
    processes. (Slow: a second training of the quick models, about 2.5 minutes; ``make test-slow``
    runs it.)"""
    from ctmap.reproduce import reproduce

    out, _ = quick_run
    saved = json.loads((out / "results.json").read_text())
    g = saved["gains"]
    again = reproduce(tmp_path / "R2", quick=True, seed=0, twin_dir=small_twin_dir, steps=["pairs", "gains", "model"],
                      workers=1)
    assert again["pairs"] == saved["pairs"]
    assert np.isclose(again["gains"]["cum_power_ratio"]["median"], g["cum_power_ratio"]["median"])
    m0, m1 = saved["model"], again["model"]
    assert [r["model"] for r in m1["table1"]] == [r["model"] for r in m0["table1"]]
    # constrained decoding stops on a wall-clock cap per query (an A* row then answers with its last
    # greedy pass), so on a busy machine such a row may differ between runs; a row that took less than
    # one cap in both runs cannot have hit it, and every row that decodes without a cap must be equal
    cap = m0["decode_time_limit_s"]

    def clock_bound(name):
        return "constrained" in name and cap is not None and max(
            m.get("predict_time_s", {}).get(name, 0.0) for m in (m0, m1)) >= cap

    compared = 0
    for a, b in zip(m0["table1"] + m0["ablations"], m1["table1"] + m1["ablations"]):
        if not clock_bound(a["model"]):
            scalars = [k for k, v in a.items() if not isinstance(v, list)]  # the CIs are [lo, hi] lists
            assert {k: a[k] for k in scalars} == pytest.approx({k: b[k] for k in scalars}, nan_ok=True), a["model"]
            for k in set(a) - set(scalars):
                assert a[k] == pytest.approx(b[k]), (a["model"], k)
            compared += 1
    assert compared >= len(m0["table1"]) + len(m0["ablations"]) - 4  # at most the four constrained rows skipped
    assert "--workers 1" in again["run"]["command"]


def test_step_general_options_are_checked_before_anything_runs(tmp_path):
    """Step general without step model, or a seed count below one: a clear error, nothing written."""
    from ctmap.errors import InvalidQuery
    from ctmap.reproduce import reproduce

    with pytest.raises(InvalidQuery, match="needs step model in the same run"):
        reproduce(tmp_path / "R", steps=["general"])
    with pytest.raises(InvalidQuery, match="--seeds must be 1 or more"):
        reproduce(tmp_path / "R", quick=True, seeds=0)
    assert not (tmp_path / "R").exists()
