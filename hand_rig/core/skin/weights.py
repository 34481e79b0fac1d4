"""Skin weights: the paper's rigid link surfaces, optionally blended across the joints.

The paper moves every link surface rigidly with its link (weight 1.0) and shares the
edge lines between neighbouring link surfaces, so the skin stays connected but the
edges that cross a bending joint stretch. ``blend > 0`` (our option, not the paper's)
ramps the weights of the vertices within ``blend x link width`` of a moving joint
linearly from the parent link to the child link, which spreads the bend over several
sections; at ``blend = 0`` every vertex has one link with weight 1.0.
"""

from __future__ import annotations

import numpy as np

from ..errors import HandRigError
from ..skeleton import LINKS, POINT_NAMES


def joint_weights(mesh, skeleton, blend=0.0):
    """Two links and weights per vertex.

    Parameters
    ----------
    mesh : SkinMesh
        Vertices and their link labels.
    skeleton : Skeleton
        The placement the mesh was cut with.
    blend : float
        Half-width of the blend band at each moving joint, in units of the child link's
        width; 0 = rigid (the paper).

    Returns
    -------
    links : numpy.ndarray
        ``(V, 2)`` int link indices.
    weights : numpy.ndarray
        ``(V, 2)`` float weights summing to 1 (``weights[:, 1] == 0`` where rigid).
    """
    if not (np.isfinite(blend) and 0.0 <= blend <= 3.0):
        raise HandRigError(f"must be between 0 and 3; got {blend!r}", where="joint_blend")
    v = mesh.vertices
    lab = mesh.labels
    links = np.column_stack([lab, lab]).astype(np.int64)
    weights = np.zeros((len(v), 2))
    weights[:, 0] = 1.0
    if blend == 0.0:
        return links, weights
    best = np.full(len(v), np.inf)
    idx = {n: i for i, n in enumerate(POINT_NAMES)}
    for c, link in enumerate(LINKS):
        if link.parent < 0 or not link.axes:
            continue  # the root, and rigid joints (index/middle CMC), never bend
        p = link.parent
        joint = skeleton.points[idx[link.head]]
        y = skeleton.rest[c, :3, 1]
        width = skeleton.link_width(link.name)
        band = blend * width
        sel = np.where((lab == c) | (lab == p))[0]
        rel = v[sel] - joint
        t = rel @ y
        radial = np.linalg.norm(rel - np.outer(t, y), axis=1)
        near = (np.abs(t) < band) & (radial < 1.5 * width) & (np.abs(t) < best[sel])
        ids = sel[near]
        w_child = np.clip(0.5 + 0.5 * t[near] / band, 0.0, 1.0)
        links[ids, 0], links[ids, 1] = p, c
        weights[ids, 0], weights[ids, 1] = 1.0 - w_child, w_child
        best[ids] = np.abs(t[near])
    return links, weights
