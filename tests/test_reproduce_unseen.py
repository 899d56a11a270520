"""Step 7 of ``ctmap reproduce``: the full route model scored on an area it never trained on, zero-shot
and adapted. A small synthetic twin of another layout stands in for the unseen area, the conftest's
tiny agnostic model (trained on the ``synthetic`` twin) for step 4's full model."""

import dataclasses
import json
import shutil

import pytest

from test_reproduce import numbers_in, report_numbers

KEYS = {"model", "decoding", "split", "area", "seed", "n", "coverage", "coverage_ci95", "success", "success_ci95",
        "optimality", "edit_distance", "exact_share", "label"}


AREA = "other-town"  # the stand-in's name (the twin's own, synthetic-5, would put a stray digit in the report)


@pytest.fixture(scope="module")
def area_dir(tmp_path_factory, other_twin):
    twin = other_twin.copy()
    twin.manifest["name"] = AREA
    return twin.save(tmp_path_factory.mktemp("unseen_area") / "twin")


def _cfg(out, area_dir, **kw):
    from ctmap.reproduce import ReproduceConfig, unseen_area

    return ReproduceConfig(out, quick=True, workers=1, model_preset="tiny-agnostic", unseen_areas=(unseen_area(area_dir),),
                           unseen_pairs=40,
                           unseen_queries=4, unseen_preset="adapt-quick", unseen_time_limit_s=None, **kw)


@pytest.fixture(scope="module")
def unseen_run(tmp_path_factory, synthetic, agnostic, area_dir):
    """Step 7 on the stand-in area: (config, results)."""
    from ctmap.reproduce import step_unseen

    out = tmp_path_factory.mktemp("unseen_run") / "R"
    shutil.copytree(agnostic[0], out / "models" / "full")
    cfg = _cfg(out, area_dir)
    results = {"model_rows": [{"label": "a row of step 4", "area": "synthetic-0"}]}
    step_unseen(cfg, synthetic, results)
    return cfg, results


def test_unseen_rows_follow_the_model_rows_contract(unseen_run):
    cfg, results = unseen_run
    area = AREA
    rows = [r for r in results["model_rows"] if r["area"] == area]
    assert len(results["model_rows"]) == 1 + len(rows)  # appended after step 4's rows
    assert {r["model"] for r in rows} == {"oracle", "shortest", "paper", "full", f"full, adapted to {area}"}
    for r in rows:
        assert KEYS <= set(r) and r["n"] == 4 and r["split"] == "source" and r["seed"] == cfg.seed
        for k in ("coverage", "success"):
            lo, hi = r[k + "_ci95"]
            assert lo - 1e-9 <= r[k] <= hi + 1e-9, (r["label"], k)
        model_row = r["model"] not in ("oracle", "shortest", "paper")
        assert r["decoding"] == ("constrained A*" if model_row else "builtin")
        assert (r["exact_share"] is not None) == model_row
    oracle = next(r for r in rows if r["model"] == "oracle")
    assert oracle["coverage"] == pytest.approx(100.0) and oracle["success"] == pytest.approx(100.0)


def test_unseen_block_records_the_area_and_its_adaptation(unseen_run, area_dir):
    cfg, results = unseen_run
    u = results["unseen"]
    assert u["trained_on"] == "synthetic-0" and u["pairs"] == 40 and u["adapt_preset"] == "adapt-quick"
    (a,) = u["areas"]
    assert a["area"] == AREA and a["cached"] and a["twin_dir"] == str(area_dir)
    assert a["n_pairs"] == 40 and a["n_test"] == 4 and a["n_train"] > 0 and a["split"]["rule"] == "source"
    assert a["adaptation"]["steps"] == a["adaptation"]["steps_planned"] > 0 and not a["adaptation"]["capped"]
    assert [row["model"] for row in a["rows"]][:3] == ["oracle (exact inverse-signal search)", "shortest route",
                                                       "paper's Algorithm 1"]
    assert all(row["n"] == 4 for row in a["rows"])
    # the adapted model starts from the full model of step 4, with its architecture (map-agnostic, sight)
    full = cfg.out / "models" / "full"
    run = json.loads((cfg.out / "unseen" / a["key"] / "adapted" / "run.json").read_text())
    assert run["init_model"] == str(full.resolve()) == a["init_model"]
    assert run["preset"]["agnostic"] and run["preset"]["sight"]
    preds = sorted((cfg.out / "unseen" / a["key"] / "predictions").glob("*.jsonl"))
    assert len(preds) == 2 and all(len(p.read_text().splitlines()) == 4 for p in preds)


def test_unseen_section_of_the_report(unseen_run):
    from ctmap.reproduce.report import Report, _report_unseen

    _, results = unseen_run
    r = Report(results)
    _report_unseen(r, results)
    text = r.text()
    assert "## 7. The route model on unseen areas" in text and "never saw" in text
    area = results["unseen"]["areas"][0]["area"]
    assert text.count(f"| {area} |") == 5  # the two model rows and the three references
    stray = [n for n in report_numbers(text) if n not in numbers_in(results)]
    assert not stray, stray


def test_unseen_step_needs_the_full_model(tmp_path, synthetic, agnostic, area_dir):
    from ctmap.errors import InvalidInput
    from ctmap.reproduce import reproduce, step_unseen

    with pytest.raises(InvalidInput, match="full route model of step 'model'"):
        step_unseen(_cfg(tmp_path / "R", area_dir), synthetic, {})
    # through the driver: refused before any step runs, nothing written
    twin_dir = synthetic.copy().save(tmp_path / "T")
    with pytest.raises(InvalidInput, match="run step model first"):
        reproduce(tmp_path / "R2", twin_dir=twin_dir, steps=["unseen"], unseen=[str(area_dir)])
    assert not (tmp_path / "R2").exists()
    # a model that reads its own twin's coordinates cannot be scored on another area
    out = tmp_path / "R3"
    shutil.copytree(agnostic[0], out / "models" / "full")
    run_file = out / "models" / "full" / "run.json"
    run = json.loads(run_file.read_text())
    run_file.write_text(json.dumps({**run, "preset": {**run["preset"], "agnostic": False}}))
    with pytest.raises(InvalidInput, match="absolute coordinates"):
        step_unseen(_cfg(out, area_dir), synthetic, {})


def test_unseen_areas_by_name_or_directory(tmp_path, area_dir):
    from ctmap.errors import InvalidQuery
    from ctmap.reproduce import QUICK_UNSEEN, UNSEEN_AREAS, ReproduceConfig, unseen_area
    from ctmap.reproduce.config import QUICK_PRESETS
    from ctmap.reproduce.steps_unseen import area_twin, start_builds

    assert unseen_area("town", quick=True) is QUICK_UNSEEN and unseen_area("etoile").source == {"sionna_scene": "etoile"}
    assert unseen_area(area_dir).twin_dir == area_dir
    with pytest.raises(InvalidQuery, match="unknown unseen area"):
        unseen_area(tmp_path / "nowhere")
    full, quick = ReproduceConfig.make(tmp_path), ReproduceConfig.make(tmp_path, quick=True)
    assert [a.key for a in full.unseen_areas] == ["town", "etoile"] and [a.key for a in quick.unseen_areas] == ["town"]
    assert full.model_preset == "agnostic" and QUICK_PRESETS[quick.model_preset].agnostic
    assert QUICK_PRESETS[quick.model_preset].sight and max(full.unseen_pairs, quick.unseen_pairs) <= 200
    # a named area's twin is built once under <out>/unseen/<key>/twin and found there afterwards
    shutil.copytree(area_dir, tmp_path / "unseen" / "town" / "twin")
    twin, cached = area_twin(full, UNSEEN_AREAS["town"])
    assert cached and twin.manifest["name"] == AREA
    # nothing to build in the background: the town's twin is on disk, a directory area is used as it is
    assert start_builds(dataclasses.replace(full, unseen_areas=(UNSEEN_AREAS["town"], unseen_area(area_dir)))) is None
