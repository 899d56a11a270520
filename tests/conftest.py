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
