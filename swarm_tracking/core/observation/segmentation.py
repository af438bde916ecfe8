"""A.3 edge enhancement and segmentation of an updated sweep (docs/algorithms.md A.3, paper §3.1):
circular 1-D Sobel, cuts at strong edges and valid/invalid transitions (wrap-around at +-pi included)."""

from __future__ import annotations

import numpy as np

from swarm_tracking.core.observation.measurement import next_cells, previous_cells


def edge_gradient(distances, valid) -> tuple[np.ndarray, np.ndarray]:
    """Circular 1-D Sobel of the distance array (docs/algorithms.md A.3, paper §3.1 "Sobel edge detection").

    Smoothing S = [1 2 1]/4 * D, derivative G = [-1 0 1]/2 * S (so G ~ dD/dk in m per cell), both
    circular (cell K-1 neighbours cell 0, across +-pi). At the ends of a run of valid cells the
    missing neighbour is replaced by the cell itself (replicate padding), so "no return" (0)
    does not read as a huge edge: valid/invalid transitions are cuts in their own right.
    Returns (S, G), 0 on invalid cells.
    """
    valid = np.asarray(valid, dtype=bool)
    d = np.where(valid, np.asarray(distances, dtype=float), 0.0)

    prev_valid, next_valid = previous_cells(valid), next_cells(valid)

    def neighbours(values):
        prev = np.where(prev_valid, previous_cells(values), values)
        nxt = np.where(next_valid, next_cells(values), values)
        return prev, nxt

    prev, nxt = neighbours(d)
    smoothed = np.where(valid, 0.25 * prev + 0.5 * d + 0.25 * nxt, 0.0)
    prev, nxt = neighbours(smoothed)
    gradient = np.where(valid, 0.5 * (nxt - prev), 0.0)
    return smoothed, gradient


def _circular_runs(mask: np.ndarray) -> list[np.ndarray]:
    """Maximal runs of True in a circular boolean array, as index arrays in sweep order."""
    k = len(mask)
    if not mask.any():
        return []
    if mask.all():
        return [np.arange(k)]
    starts = np.nonzero(mask & ~previous_cells(mask))[0]
    ends = np.nonzero(mask & ~next_cells(mask))[0]
    runs = []
    for start in starts:
        end = ends[np.searchsorted(ends, start) % len(ends)]
        runs.append((start + np.arange((end - start) % k + 1)) % k)
    return runs


def segment_cuts(
    distances,
    valid,
    edge_threshold: float = 0.02,
    edge_threshold_rel: float = 0.15,
) -> np.ndarray:
    """Boolean (K,): cut[k] = the sweep is split between cell k and cell k+1 (mod K) (A.3).

    Cuts are (a) every pair that is not valid on both sides (valid/invalid transitions) and
    (b) one cut per run of Sobel edge cells (|G| > edge_threshold + edge_threshold_rel * S).
    (choice) A step of height h spreads over four cells of G (h/8, 3h/8, 3h/8, h/8), so cutting
    at every edge cell would eat two cells off each surface; the cut goes between the two
    adjacent cells of the run (or its borders) with the largest raw |D[k+1] - D[k]|, i.e. at
    the depth step itself.
    """
    valid = np.asarray(valid, dtype=bool)
    d = np.where(valid, np.asarray(distances, dtype=float), 0.0)
    smoothed, gradient = edge_gradient(d, valid)
    pair_valid = valid & next_cells(valid)
    cut = ~pair_valid
    jump = np.where(pair_valid, np.abs(next_cells(d) - d), -1.0)  # jump[k]: between k and k+1
    edge = valid & (np.abs(gradient) > edge_threshold + edge_threshold_rel * smoothed)
    k = len(d)
    for run in _circular_runs(edge):
        candidates = np.concatenate([[(run[0] - 1) % k], run])  # pairs touching the run's cells
        best = candidates[np.argmax(jump[candidates])]
        if jump[best] >= 0.0:
            cut[best] = True
    return cut


def segment_sweep(valid, cut) -> list[np.ndarray]:
    """Segments = runs of valid cells between cuts, as cell-index arrays in sweep order (A.3).

    Circular: a surface across +-pi (cells K-1 and 0) is one segment. A sweep with no cut at
    all (every cell valid and no edge) is one segment starting at cell 0.
    """
    valid = np.asarray(valid, dtype=bool)
    cut = np.asarray(cut, dtype=bool)
    k = len(valid)
    if not valid.any():
        return []
    cut_after = np.nonzero(cut)[0]
    if len(cut_after) == 0:
        return [np.arange(k)]
    starts = np.nonzero(valid & previous_cells(cut))[0]
    segments = []
    for start in starts:
        end = cut_after[np.searchsorted(cut_after, start) % len(cut_after)]
        segments.append((start + np.arange((end - start) % k + 1)) % k)
    return segments
