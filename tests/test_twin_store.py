"""Twin directories: round trip, atomic writes (failed and killed saves), clear load errors, GeoTIFF."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ctmap.errors import InvalidInput, InvalidTwin
from ctmap.twin.model import Twin
from ctmap.twin.store import save_twin
from ctmap.twin.synthetic import synthetic_twin


def _twin():
    t = synthetic_twin(nx=60, ny=40, n_buildings=4, n_bs=2, seed=3)
    t.manifest["crs"] = {"epsg": "EPSG:32635", "origin_utm_m": [385000.0, 6671000.0]}
    return t


def test_round_trip(tmp_path):
    t = _twin()
    t.extra_arrays["building_height_m"] = np.where(t.walkable, 0, 12.0).astype(np.float32)
    save_twin(t, tmp_path / "tw")
    u = Twin.load(tmp_path / "tw")
    assert (u.path_gain == t.path_gain).all() and (u.walkable == t.walkable).all()
    assert (u.extra_arrays["building_height_m"] == t.extra_arrays["building_height_m"]).all()
    assert [b.to_dict() for b in u.base_stations] == [b.to_dict() for b in t.base_stations]
    assert [lm.to_dict() for lm in u.landmarks] == [lm.to_dict() for lm in t.landmarks]
    assert np.array_equal(u.rss_dbm, t.rss_dbm) and u.info()["grid"] == {"nx": 60, "ny": 40, "cell_size_m": 1.0}
    assert np.allclose(u.wgs84_to_local(u.local_to_wgs84([[10.0, 20.0]])), [[10.0, 20.0]], atol=1e-6)


def test_failed_save_keeps_previous_twin(tmp_path):
    t = _twin()
    save_twin(t, tmp_path / "tw")
    t2 = t.copy()
    t2.path_gain[:] = 0

    def boom(tmp):
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        save_twin(t2, tmp_path / "tw", extra_files=boom)
    u = Twin.load(tmp_path / "tw")
    assert (u.path_gain == t.path_gain).all()
    assert [p.name for p in tmp_path.iterdir()] == ["tw"]  # no temporary left behind


def test_killed_save_leaves_previous_twin_loadable(tmp_path):
    t = _twin()
    save_twin(t, tmp_path / "tw")
    code = f"""
import time, numpy as np
from ctmap.twin.model import Twin
from ctmap.twin.store import save_twin
t = Twin.load({str(tmp_path / 'tw')!r}); t.path_gain[:] = 0
def slow(tmp):
    open({str(tmp_path / 'started')!r}, 'w').close(); time.sleep(60)
save_twin(t, {str(tmp_path / 'tw')!r}, extra_files=slow)
"""
    p = subprocess.Popen([sys.executable, "-c", code])
    for _ in range(600):
        if (tmp_path / "started").exists():
            break
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    u = Twin.load(tmp_path / "tw")
    assert (u.path_gain == t.path_gain).all()


def test_load_errors(tmp_path):
    with pytest.raises(InvalidTwin, match="does not exist"):
        Twin.load(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InvalidTwin, match="not a twin directory"):
        Twin.load(tmp_path / "empty")
    save_twin(_twin(), tmp_path / "tw")
    mf = tmp_path / "tw" / "twin.json"
    m = json.loads(mf.read_text())
    mf.write_text(json.dumps({**m, "format_version": 99}))
    with pytest.raises(InvalidTwin, match="newer"):
        Twin.load(tmp_path / "tw")
    mf.write_text(json.dumps(m))
    data = tmp_path / "tw" / "arrays" / "path_gain_data.npy"
    good = data.read_bytes()
    np.save(data, np.zeros(7, np.float32))  # fewer values than the window table says
    with pytest.raises(InvalidTwin, match="corrupt"):
        Twin.load(tmp_path / "tw")
    data.write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(InvalidTwin, match="corrupt"):
        Twin.load(tmp_path / "tw")
    data.write_bytes(good)
    mf.write_text("{ truncated")
    with pytest.raises(InvalidTwin, match="corrupt"):
        Twin.load(tmp_path / "tw")


def test_layer_stack_holds_each_bs_as_its_window(tmp_path):
    """Path gain per BS is stored as offset + array: exact round trip, values at cells, the derived
    layers equal to a dense computation, bytes that grow with the windows, and twins written before
    windows (a dense path_gain.npy) still load."""
    from ctmap.twin.stack import LayerStack

    rng = np.random.default_rng(0)
    dense = np.zeros((3, 40, 60), np.float32)
    dense[0, 5:12, 7:30] = rng.uniform(1e-9, 1e-6, (7, 23))
    dense[1] = rng.uniform(0, 1e-7, (40, 60)) * (rng.random((40, 60)) > 0.3)
    st = LayerStack.from_dense(dense)  # layer 2 is empty
    assert st.shape == (3, 40, 60) and [st.window(k)[2].shape for k in range(3)][::2] == [(7, 23), (0, 0)]
    assert np.array_equal(np.asarray(st), dense) and st.equal(dense) and (st == dense).all()
    assert st.nbytes < dense.nbytes / 2
    iy, ix = rng.integers(0, 40, 200), rng.integers(0, 60, 200)
    for k in range(3):
        assert np.array_equal(st[k], dense[k]) and np.array_equal(st[k, iy, ix], dense[k, iy, ix])
    table, flat = st.to_flat()
    assert np.array_equal(np.asarray(LayerStack.from_flat(st.shape, table, flat)), dense)
    with pytest.raises(ValueError, match="does not match"):
        LayerStack.from_flat(st.shape, table, flat[:-1])
    other = st.copy()
    other[1] = dense[0]
    assert not other.equal(st) and st.equal(dense)  # copies are independent
    # a twin: derived layers from the windows equal the dense arithmetic
    t = _twin()
    pg = np.asarray(t.path_gain).copy()
    pg[0, :, 30:] = 0  # BS 0 reaches only the west half
    t2 = Twin(pg, t.walkable, t.base_stations, manifest=t.manifest)
    p = np.array([10 ** (b.power_dbm / 10) for b in t2.base_stations], np.float32)[:, None, None]
    mw = pg * p
    best = mw.max(axis=0)
    assert np.array_equal(t2._best()[0], best) and np.array_equal(t2.serving_bs, np.where(best > 0, mw.argmax(0), -1))
    assert np.array_equal(t2.rss_bs_mw, mw) and t2.bs_rss_at(3, 40)[0] == t2.rss_floor_dbm
    # an old directory with a dense path_gain.npy
    save_twin(t2, tmp_path / "tw")
    arrays = tmp_path / "tw" / "arrays"
    assert (arrays / "path_gain_windows.npy").is_file() and not (arrays / "path_gain.npy").exists()
    assert np.array_equal(np.asarray(Twin.load(tmp_path / "tw").path_gain), pg)
    for f in ("path_gain_windows.npy", "path_gain_data.npy"):
        (arrays / f).unlink()
    np.save(arrays / "path_gain.npy", pg)
    old = Twin.load(tmp_path / "tw")
    assert np.array_equal(np.asarray(old.path_gain), pg) and np.array_equal(old.rss_dbm, t2.rss_dbm)


def test_geotiff_export(tmp_path):
    from ctmap.twin.export import read_geotiff, write_geotiff

    t = _twin()
    write_geotiff(t, tmp_path / "m.tif")
    bands, tags = read_geotiff(tmp_path / "m.tif")
    assert bands.shape == (3, t.ny, t.nx)
    assert np.allclose(bands[0][::-1], t.rss_dbm) and (bands[2][::-1] == t.walkable).all()
    assert tags[33922][3:5] == (385000.0, 6671000.0 + t.ny)  # north-west corner, UTM metres
    assert tags[34735][-1] == 32635  # ProjectedCSType
    t.manifest["crs"] = {}
    with pytest.raises(InvalidInput, match="not georeferenced"):
        write_geotiff(t, tmp_path / "x.tif")
    assert not (tmp_path / "x.tif").exists()


def test_write_atomic_keeps_old_file_on_failure_and_normal_permissions(tmp_path):
    import os

    from ctmap.fileio import write_atomic

    target = tmp_path / "out.json"
    write_atomic(target, '{"a": 1}')
    umask = os.umask(0)
    os.umask(umask)
    assert (target.stat().st_mode & 0o777) == (0o666 & ~umask)

    def broken(p):
        p.write_text("half")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        write_atomic(target, broken)
    assert target.read_text() == '{"a": 1}'
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]  # no temporary left behind


def test_cli_update_waits_for_the_writers_lock(tmp_path, synthetic):
    """`ctmap twin update` takes the same exclusive lock as a multi-worker server's writer."""
    from ctmap.twin.store import twin_lock

    d = tmp_path / "twin"
    synthetic.copy().save(d)
    bs = synthetic.base_stations[0]
    cmd = [os.path.join(os.path.dirname(sys.executable), "ctmap"), "twin", "update", str(d), "--no-figures", "--event",
           json.dumps({"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm - 3})]
    with twin_lock(d):
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(3.0)  # long enough to load and write when nothing holds the lock
        assert p.poll() is None  # still waiting for the lock
        assert Twin.load(d).version == synthetic.version
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert Twin.load(d).version == synthetic.version + 1
