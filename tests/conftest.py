import dataclasses
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def synthetic():
    """A small synthetic twin (analytic signal) for fast tests of everything above the twin."""
    from ctmap.twin.synthetic import synthetic_twin

    return synthetic_twin(nx=120, ny=90, n_buildings=10, n_bs=3, seed=0)


@pytest.fixture(scope="session")
def shared_dir():
    return SHARED


# --------------------------------------------------------------------------- twin module fixtures
SMALL_TWIN_KW = dict(size_m=(200.0, 150.0), n_bs=2, cell_size=1.0)


@pytest.fixture(scope="session")
def small_twin_dir(tmp_path_factory):
    """Directory of a small REAL ray-traced twin: the densest 200 m x 150 m window of the bundled
    central-Helsinki OSM extract at 1 m cells, 2 rooftop BS at 3.9 GHz, 1e6 rays per BS, depth 4
    (built once per session, a few seconds)."""
    from ctmap.twin.build import build_twin
    from ctmap.twin.radio import RTSettings

    out = tmp_path_factory.mktemp("small_twin") / "twin"
    build_twin(out, settings=RTSettings(samples_per_tx=1_000_000, max_depth=4, convergence_bs=-1),
               per_bs_figures=False, **SMALL_TWIN_KW)
    return out


@pytest.fixture(scope="session")
def small_twin(small_twin_dir):
    """The small ray-traced twin of :func:`small_twin_dir`, loaded (treat as read-only; copy() to edit)."""
    from ctmap.twin.model import Twin

    return Twin.load(small_twin_dir)


# --------------------------------------------------------------------------- map-agnostic route models
@pytest.fixture(scope="session")
def route_data(tmp_path_factory, synthetic):
    """The synthetic twin's 120-pair dataset that every route-model test trains on (read-only)."""
    from ctmap.semantic.dataset import build_dataset

    d = tmp_path_factory.mktemp("routes") / "D"
    build_dataset(synthetic, pairs=120, seed=0, out=d)
    return d


@pytest.fixture(scope="session")
def agnostic(tmp_path_factory, synthetic, route_data):
    from ctmap.routelm import PRESETS, train

    m = tmp_path_factory.mktemp("agn_m") / "M"
    run = train(synthetic, route_data, m, preset=dataclasses.replace(PRESETS["tiny"], agnostic=True, sight=True),
                progress=lambda s: None)
    return m, run


@pytest.fixture(scope="session")
def other_twin():
    """A twin of another size and layout than the training one."""
    from ctmap.twin.synthetic import synthetic_twin

    return synthetic_twin(nx=150, ny=70, n_buildings=8, n_bs=2, seed=5)
