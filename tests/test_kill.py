"""Crash safety proven with real kills: ``kill -9`` of ``ctmap twin build``, ``ctmap twin update``
(a power change and an obstacle re-trace) and ``ctmap dataset``, run as real processes, at points
before, during and right after their write.

The points are reached through the documented hook :func:`ctmap.fileio.crash_point`
(``CTMAP_TEST_PAUSE_AT=<point>``: the process writes ``CTMAP_TEST_PAUSE_FILE`` and waits there), so
nothing about the write is mocked: the test waits for the marker, sends SIGKILL, and then checks
that the output is exactly the old or exactly the new content (never a mix), that the version log
is intact, that leftovers are ignored by readers and removed by the next write, and that a rerun
completes. The kills of one command run side by side, each on its own copy of the old output.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ctmap.twin.live import LiveTwin
from ctmap.twin.model import Twin

SRC = Path(__file__).resolve().parents[1] / "src"
TINY = ["--size", "60x50", "--n-bs", "1", "--rays", "2e4", "--max-depth", "1", "--convergence-factor", "0"]


def cli(*args) -> list[str]:
    return [sys.executable, "-c", "from ctmap.interfaces.cli import main; main()", *map(str, args)]


def env(**extra) -> dict:
    e = {k: v for k, v in os.environ.items() if not k.startswith("CTMAP_TEST_")}
    e["PYTHONPATH"] = str(SRC) + os.pathsep + e.get("PYTHONPATH", "")
    e.update(extra)
    return e


def run(*args, check=True) -> subprocess.CompletedProcess:
    r = subprocess.run(cli(*args), env=env(), capture_output=True, text=True)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def kill_at(jobs: list[tuple[str, list]], work: Path) -> None:
    """Start every ``(point, args)`` paused at its point, wait until each is there, ``kill -9`` it."""
    procs = []
    for i, (point, args) in enumerate(jobs):
        marker = work / f"paused-{i}"
        err = open(work / f"stderr-{i}", "w")
        p = subprocess.Popen(cli(*args), env=env(CTMAP_TEST_PAUSE_AT=point, CTMAP_TEST_PAUSE_FILE=str(marker)),
                             stdout=subprocess.DEVNULL, stderr=err)
        procs.append((p, marker, point, err))
    for p, marker, point, err in procs:
        while not marker.exists():  # no time limit: the process either gets there or exits
            if p.poll() is not None:
                raise AssertionError(f"exited ({p.returncode}) before reaching {point}: {Path(err.name).read_text()[-2000:]}")
            time.sleep(0.05)
        assert marker.read_text() == point
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        err.close()
        assert p.returncode == -signal.SIGKILL


def rerun_all(argss: list[list]) -> list[subprocess.CompletedProcess]:
    procs = [subprocess.Popen(cli(*a), env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for a in argss]
    return [subprocess.CompletedProcess(p.args, p.wait(), *p.communicate()) for p in procs]


def leftovers(d: Path) -> list[str]:
    return sorted(p.name for p in d.parent.glob(f".{d.name}.*") if not p.name.endswith(".lock"))


def same_twin(a: Twin, b: Twin) -> bool:
    return (a.version == b.version and np.array_equal(a.path_gain, b.path_gain)
            and np.array_equal(a.walkable, b.walkable)
            and [x.to_dict() for x in a.base_stations] == [x.to_dict() for x in b.base_stations]
            and a.manifest.get("obstacles", []) == b.manifest.get("obstacles", []))


def log_intact(d: Path, version: int) -> None:
    rows = LiveTwin(d).versions()
    assert [r["version"] for r in rows] == list(range(1, version + 1))
    for k in range(2, version + 1):
        rec = json.loads((d / "versions" / f"v{k}.json").read_text())
        assert rec["version"] == k and rec["parent"] == k - 1
    assert [e["version"] for e in Twin.load(d).manifest.get("events", [])] == list(range(2, version + 1))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A tiny ray-traced twin built by the CLI (60 x 50 m, one BS, 2e4 rays, depth 1)."""
    d = tmp_path_factory.mktemp("tiny") / "tw"
    run("twin", "build", "--out", d, *TINY)
    return d


def copies(src: Path, root: Path, names) -> dict[str, Path]:
    out = {}
    for n in names:
        d = root / n.replace(":", "_").replace("#", "_") / src.name
        d.parent.mkdir(parents=True)
        if src.exists():
            shutil.copytree(src, d)
        out[n] = d
    return out


@pytest.mark.raytrace
def test_kill_twin_build(tiny, tmp_path):
    old = Twin.load(tiny)
    # before (arrays half written), during (complete but not in place), right after (in place)
    points = ["atomic:partial", "atomic:filled", "atomic:done"]
    dirs = copies(tiny, tmp_path, points)
    new_args = lambda d: ["twin", "build", "--out", d, *TINY, "--seed", "7", "--power-dbm", "33"]  # noqa: E731
    kill_at([(p, new_args(dirs[p])) for p in points], tmp_path)
    killed = {p: Twin.load(d) for p, d in dirs.items()}  # loads: leftovers are ignored
    for p in ("atomic:partial", "atomic:filled"):
        assert same_twin(killed[p], old), p  # the old twin, untouched
        assert leftovers(dirs[p]), "a killed write leaves its temporary directory (ignored by readers)"
    rerun = ["atomic:partial", "atomic:done"]  # one killed before its rename, one after (a build is slow)
    results = rerun_all([new_args(dirs[p]) for p in rerun])
    assert all(r.returncode == 0 for r in results), [r.stderr[-500:] for r in results]
    new = Twin.load(dirs["atomic:partial"])
    assert new.base_stations[0].power_dbm == 33 and not np.array_equal(new.path_gain, old.path_gain)
    assert same_twin(killed["atomic:done"], new)  # right after the write: the whole new twin
    for p in rerun:
        assert same_twin(Twin.load(dirs[p]), new), p  # a rerun completes, the same twin every time
        assert leftovers(dirs[p]) == [], (p, leftovers(dirs[p]))  # ... and removes what the killed run left


def _obstacle(t: Twin) -> dict:
    iy, ix = np.argwhere(t.walkable)[len(np.argwhere(t.walkable)) // 2]
    c = t.cell_size
    return {"type": "add_obstacle", "name": "truck", "material": "metal",
            "box": {"center_m": [(ix + 0.5) * c, (iy + 0.5) * c], "size_m": [6.0, 3.0, 3.0], "yaw_deg": 0.0}}


@pytest.mark.raytrace
def test_kill_twin_update(tiny, tmp_path):
    old = Twin.load(tiny)
    power = {"type": "set_power", "bs": old.base_stations[0].name, "power_dbm": old.base_stations[0].power_dbm - 7}
    ob = _obstacle(old)
    jobs = {  # point -> event; "#2": the second write of the command (its figures, after the update)
        "atomic:partial": power, "atomic:filled": power, "atomic:done": power, "atomic:filled#2": power,
        "obstacle atomic:filled": ob, "obstacle atomic:done": ob,
    }
    dirs = copies(tiny, tmp_path, jobs)
    args = lambda d, ev: ["twin", "update", d, "--event", json.dumps(ev)]  # noqa: E731
    kill_at([(p.split()[-1], args(dirs[p], ev)) for p, ev in jobs.items()], tmp_path)
    state = {}
    for p, d in dirs.items():
        t = Twin.load(d)
        assert t.version in (1, 2), p
        log_intact(d, t.version)
        if t.version == 1:
            assert same_twin(t, old), p  # the old version, untouched
        elif jobs[p] is power:
            assert t.base_stations[0].power_dbm == power["power_dbm"] and np.array_equal(t.path_gain, old.path_gain)
        else:
            assert [o["name"] for o in t.manifest["obstacles"]] == ["truck"] and t.walkable.sum() < old.walkable.sum()
        state[p] = t
    for p in ("atomic:partial", "atomic:filled", "obstacle atomic:filled"):
        assert state[p].version == 1, p  # killed before its rename: the old version
    for p in ("atomic:done", "atomic:filled#2", "obstacle atomic:done"):
        assert state[p].version == 2, p  # killed right after: the new version, whole
    results = rerun_all([args(dirs[p], ev) for p, ev in jobs.items()])
    for (p, ev), r in zip(jobs.items(), results):
        t = Twin.load(dirs[p])
        if ev is ob and state[p].version == 2:  # the obstacle is there already: a clean refusal
            assert r.returncode == 2 and r.stderr.strip().startswith("InvalidEvent:") and "Traceback" not in r.stderr
            assert t.version == 2
            assert leftovers(dirs[p])  # it wrote nothing, so the killed run's temporary copy is still there
            run("twin", "update", dirs[p], "--no-figures", "--event", json.dumps({"type": "remove_obstacle", "name": "truck"}))
            t = Twin.load(dirs[p])
            assert t.version == 3 and t.manifest["obstacles"] == []
        else:
            assert r.returncode == 0, (p, r.stderr[-500:])
            assert t.version == state[p].version + 1, p
        log_intact(dirs[p], t.version)
        assert leftovers(dirs[p]) == [], (p, leftovers(dirs[p]))
    # the re-traced version of a killed-then-rerun update equals the one of an update killed after its write
    rerun, whole = Twin.load(dirs["obstacle atomic:filled"]), state["obstacle atomic:done"]
    assert np.array_equal(rerun.path_gain, whole.path_gain) and np.array_equal(rerun.walkable, whole.walkable)


def _dataset_files(d: Path) -> dict:
    meta = json.loads((d / "metadata.json").read_text())
    train, val, test = ([json.loads(x) for x in (d / f"{k}.jsonl").read_text().splitlines()]
                        for k in ("train", "val", "test"))
    # one run's files: the counts, the ids and the seed agree across the four files
    assert len(train) == meta["train"] and len(val) == meta["val"] and len(test) == meta["test"]
    assert sorted(r["id"] for r in train + val + test) == sorted(r["id"] for r in meta["records"])
    assert {r["meta"]["seed"] for r in train + val + test} == {meta["seed"]}
    return {"meta": {k: v for k, v in meta.items() if k != "timings_s"}, "train": train, "val": val, "test": test}


def test_kill_dataset(synthetic, tmp_path):
    twin = tmp_path / "twin"
    synthetic.copy().save(twin)
    base = tmp_path / "base" / "ds"
    run("dataset", twin, "--out", base, "--pairs", "30", "--seed", "0")
    old = _dataset_files(base)
    points = ["atomic:start", "atomic:filled", "atomic:swapped", "atomic:done"]
    dirs = copies(base, tmp_path, points)
    args = lambda d: ["dataset", twin, "--out", d, "--pairs", "30", "--seed", "1"]  # noqa: E731
    kill_at([(p, args(dirs[p])) for p in points], tmp_path)
    ref = tmp_path / "ref" / "ds"
    run(*args(ref))
    new = _dataset_files(ref)
    assert new["meta"]["seed"] == 1 and new != old
    for p in ("atomic:start", "atomic:filled"):
        assert _dataset_files(dirs[p]) == old, p
    for p in ("atomic:swapped", "atomic:done"):  # exchanged into place in one step: the new dataset
        assert _dataset_files(dirs[p]) == new, p
    results = rerun_all([args(d) for d in dirs.values()])
    assert all(r.returncode == 0 for r in results), [r.stderr[-500:] for r in results]
    for p, d in dirs.items():
        assert _dataset_files(d) == new, p
        assert leftovers(d) == [], (p, leftovers(d))


def test_kill_between_two_renames_is_recovered(synthetic, tmp_path):
    """Where the atomic exchange is not available, a kill between the two renames leaves the old twin
    aside; the next read puts it back (and the next write removes the leftovers)."""
    d = tmp_path / "tw"
    synthetic.copy().save(d)
    ev = json.dumps({"type": "set_power", "bs": synthetic.base_stations[0].name, "power_dbm": 21})
    marker = tmp_path / "paused"
    p = subprocess.Popen(cli("twin", "update", d, "--event", ev, "--no-figures"),
                         env=env(CTMAP_TEST_PAUSE_AT="atomic:swapped", CTMAP_TEST_PAUSE_FILE=str(marker),
                                 CTMAP_NO_RENAME_EXCHANGE="1"), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    while not marker.exists():
        assert p.poll() is None, p.stderr.read()
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert not d.exists() and any(".old-" in n for n in leftovers(d))  # between the renames
    t = Twin.load(d)
    assert t.version == 1 and t.base_stations[0].power_dbm == synthetic.base_stations[0].power_dbm
    run("twin", "update", d, "--event", ev, "--no-figures")
    assert Twin.load(d).version == 2 and leftovers(d) == []
