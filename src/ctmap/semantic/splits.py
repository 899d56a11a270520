"""How a dataset's pairs are split into train, validation and test, so that test numbers mean
generalization and not recall.

Three rules (``ctmap dataset --split``):

- ``source`` (the default): pairs are grouped by source, and sources closer than ``min_separation_m``
  (default 20 m) to each other are linked into one cluster (single linkage); each cluster goes wholly to
  one side. So no test source is a training source, every test source is at least ``min_separation_m``
  from every training source, and since the batch router shares search trees only between pairs of one
  source, no test route is a branch of a training route's tree.
- ``region``: a held-out part of the map holds both endpoints of every test pair and no endpoint of a
  training or validation pair. The region is an axis-aligned box in local metres, by default the
  north-east quadrant of the map (``--region x0,y0,x1,y1`` chooses another); test pairs are drawn
  inside it and the others outside it, each from the largest walkable area's cells.
- ``pair``: the paper's rule, pairs shuffled and cut (the former default; a test source is usually a
  training source too).

The validation split (``val_fraction``, default 0.1) is carved from the training side by the same
rule (whole clusters for ``source``; outside the region for ``region``), for tuning decoding constants
without touching the test split. The assignment depends only on the pairs and the seed.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidQuery

SPLITS = ("source", "region", "pair")
DEFAULT_SPLIT = "source"
DEFAULT_MIN_SEPARATION_M = 20.0
DEFAULT_VAL_FRACTION = 0.1


def check_split(split: str, test_fraction: float, val_fraction: float) -> None:
    if split not in SPLITS:
        raise InvalidQuery(f"unknown split '{split}'; choose one of {', '.join(SPLITS)}")
    if not 0.0 < test_fraction < 1.0:
        raise InvalidQuery("test_fraction must be between 0 and 1")
    if not 0.0 <= val_fraction < 1.0 - test_fraction:
        raise InvalidQuery(f"val_fraction must be at least 0 and below 1 - test_fraction ({1 - test_fraction:g})")


def source_clusters(sources_m: np.ndarray, min_separation_m: float) -> np.ndarray:
    """Cluster label of each source (``[n, 2]`` metres): sources closer than ``min_separation_m`` are
    linked, transitively (single linkage), so two clusters are at least that far apart."""
    from scipy.spatial import cKDTree

    n = len(sources_m)
    parent = np.arange(n)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if min_separation_m > 0 and n > 1:
        for i, j in cKDTree(sources_m).query_pairs(r=float(min_separation_m) - 1e-9):
            ri, rj = find(i), find(j)
            if ri != rj:
                parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([find(i) for i in range(n)])
    _, labels = np.unique(roots, return_inverse=True)
    return labels


def assign_by_groups(group: np.ndarray, seed: int, test_fraction: float, val_fraction: float) -> list[str]:
    """``"train" | "val" | "test"`` per item, whole groups to one side: groups in a seeded random order
    fill test, then validation, each until it holds its share of the items (the last group may take a
    side past its share); the rest is training."""
    group = np.asarray(group)
    n = len(group)
    ids, counts = np.unique(group, return_counts=True)
    want_test = max(1, int(round(test_fraction * n))) if n > 1 else 0
    want_val = int(round(val_fraction * n))
    side, n_test, n_val = {}, 0, 0
    for k in np.random.default_rng(seed + 1).permutation(len(ids)):
        if n_test < want_test:
            side[ids[k]], n_test = "test", n_test + counts[k]
        elif n_val < want_val:
            side[ids[k]], n_val = "val", n_val + counts[k]
        else:
            side[ids[k]] = "train"
    if n > 1 and "train" not in side.values():
        raise InvalidQuery(f"only {len(ids)} source clusters: too few for a source split with a training side; "
                           "draw more pairs, lower --min-separation, or use --split pair")
    return [side[g] for g in group]


def source_split(pairs_cells, cell_size: float, seed: int, test_fraction: float, val_fraction: float,
                 min_separation_m: float = DEFAULT_MIN_SEPARATION_M) -> tuple[list[str], dict]:
    """The ``source`` rule: sides per pair and facts (clusters, the least test-train source distance)."""
    src = np.array([p[0] for p in pairs_cells], np.float64)
    uniq, inv = np.unique(src, axis=0, return_inverse=True)
    centres = (uniq + 0.5) * cell_size
    clusters = source_clusters(centres, min_separation_m)
    sides = assign_by_groups(clusters[inv.ravel()], seed, test_fraction, val_fraction)
    side_of_src = {}
    for i, s in zip(inv.ravel(), sides):
        side_of_src[int(i)] = s
    test = centres[[i for i, s in side_of_src.items() if s == "test"]]
    other = centres[[i for i, s in side_of_src.items() if s != "test"]]
    gap = float(np.min(np.hypot(*(test[:, None, :] - other[None, :, :]).transpose(2, 0, 1)))) if len(test) and len(other) else None
    return sides, {"min_separation_m": float(min_separation_m), "sources": int(len(uniq)),
                   "clusters": int(clusters.max() + 1) if len(clusters) else 0,
                   "least_test_to_train_source_m": gap}


def pair_split(n: int, seed: int, test_fraction: float, val_fraction: float) -> list[str]:
    """The ``pair`` rule: a seeded shuffle; the first share is test, the next validation."""
    order = np.random.default_rng(seed + 1).permutation(n)
    n_test = max(1, int(round(test_fraction * n))) if n > 1 else 0
    n_val = int(round(val_fraction * n))
    sides = ["train"] * n
    for k, i in enumerate(order):
        sides[i] = "test" if k < n_test else "val" if k < n_test + n_val else "train"
    return sides


def region_box(shape, cell_size: float, region=None) -> tuple[float, float, float, float]:
    """The held-out box ``(x0, y0, x1, y1)`` in metres: ``region`` when given, else the north-east quadrant."""
    ny, nx = shape
    w, h = nx * cell_size, ny * cell_size
    box = (w / 2, h / 2, w, h) if region is None else tuple(float(v) for v in region)
    if len(box) != 4 or not (0 <= box[0] < box[2] <= w and 0 <= box[1] < box[3] <= h):
        raise InvalidQuery(f"--region {region} must be x0,y0,x1,y1 metres inside the map (0..{w:g} x 0..{h:g})")
    return box


def region_mask(shape, cell_size: float, box) -> np.ndarray:
    """Cells whose centres lie in ``box``."""
    ny, nx = shape
    xs = (np.arange(nx) + 0.5) * cell_size
    ys = (np.arange(ny) + 0.5) * cell_size
    inx = (xs >= box[0]) & (xs < box[2])
    iny = (ys >= box[1]) & (ys < box[3])
    return iny[:, None] & inx[None, :]
