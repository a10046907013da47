"""Clusters of a many-body configuration (numba): disks joined when their surface gap is below a threshold,
found by union-find over a cell grid.

Conventions (DESIGN.md section 2): unit radius, periodic square box of side ``box``, positions in ``[0, box)``;
gap = centre distance - 2 (minimum image). The slow, obviously correct twin is
:func:`collapsecli.core.many_body.structure.cluster_labels_twin` (all pairs, plain numpy).
"""

import math

import numpy as np

from collapsecli.kernels.jit import kernel


@kernel(inline="always")
def _find(parent, i):
    """Root of i's tree, halving the path on the way (each visited node points to its grandparent)."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@kernel
def cluster_labels(x, y, box, threshold):
    """Cluster label of each disk (the smallest disk index of its cluster), int64 ``(N,)``.

    Disks i, k are joined if their surface gap ``|x_k - x_i| - 2`` (minimum image) is below ``threshold``. The
    grid has ``M = floor(box / (2 + threshold))`` cells per side, so a joined pair sits in the same or in
    neighbouring cells; with fewer than 3 cells per side every pair is tested.
    """
    n = x.shape[0]
    parent = np.arange(n)
    reach = 2.0 + threshold
    m = int(math.floor(box / reach))
    if m < 3:
        m = 1
    s = box / m
    head = -np.ones(m * m, dtype=np.int64)
    nxt = -np.ones(n, dtype=np.int64)
    cx = np.empty(n, dtype=np.int64)
    cy = np.empty(n, dtype=np.int64)
    for i in range(n):
        gx = min(max(int(math.floor(x[i] / s)), 0), m - 1)
        gy = min(max(int(math.floor(y[i] / s)), 0), m - 1)
        cx[i] = gx
        cy[i] = gy
        nxt[i] = head[gx + m * gy]
        head[gx + m * gy] = i
    span = 1 if m >= 3 else 0
    for i in range(n):
        for a in range(-span, span + 1):
            gx = (cx[i] + a) % m
            for b in range(-span, span + 1):
                gy = (cy[i] + b) % m
                k = head[gx + m * gy]
                while k >= 0:
                    if k > i:
                        dx = x[k] - x[i]
                        dy = y[k] - y[i]
                        dx -= box * math.floor(dx / box + 0.5)
                        dy -= box * math.floor(dy / box + 0.5)
                        if math.sqrt(dx * dx + dy * dy) - 2.0 < threshold:
                            ri = _find(parent, i)
                            rk = _find(parent, k)
                            if ri != rk:  # the smaller index becomes the root: labels are cluster minima
                                if ri < rk:
                                    parent[rk] = ri
                                else:
                                    parent[ri] = rk
                    k = nxt[k]
    labels = np.empty(n, dtype=np.int64)
    for i in range(n):
        labels[i] = _find(parent, i)
    return labels
