"""Skin weights: the paper's rigid link surfaces, optionally blended across the joints.

The paper moves every link surface rigidly with its link (weight 1.0) and shares the
edge lines between neighbouring link surfaces, so the skin stays connected but the
edges that cross a bending joint stretch. ``blend > 0`` (our option, not the paper's)
ramps the weights of the vertices within ``blend x link width`` of a moving joint
linearly from the parent link to the child link, which spreads the bend over several
sections; at ``blend = 0`` every vertex has one link with weight 1.0.

:func:`surface_weights` (also our option) blends over the surface instead: each link's
weight falls off linearly with the geodesic distance (along the mesh edges) from the
link's own surface, over ``band x link width``, and the weights are normalised. A vertex
keeps weight 1.0 for its own link far from the other link surfaces, the shared edge
lines between neighbouring surfaces split the motion evenly, and, unlike
:func:`joint_weights`, it also blends neighbours that are not parent and child: the webs
between the fingers and between thumb and index, and the palm between metacarpals that
move (ring, little) and those that do not.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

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


def mesh_edges(faces):
    """Unique undirected edges of a triangle mesh.

    Parameters
    ----------
    faces : numpy.ndarray
        ``(F, 3)`` int triangles.

    Returns
    -------
    numpy.ndarray
        ``(E, 2)`` int vertex pairs, each sorted, rows unique.
    """
    f = np.asarray(faces, np.int64)
    return np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]),
                             axis=1), axis=0)


def surface_weights(mesh, skeleton, band=1.0):
    """Weights blended over the surface between neighbouring link surfaces.

    The raw weight of link ``l`` at a vertex labelled ``m`` is
    ``max(0, 1 - d / (band * min(width_l, width_m)))``, where ``d`` is the shortest path
    along the mesh edges from the vertex to the nearest vertex labelled ``l`` (0 on
    ``l``'s own surface) and the widths are :meth:`Skeleton.link_width` (the narrower
    link of the pair sets the reach, the same from either side); the weights are then
    normalised to sum to 1. Distances
    along the surface (not straight lines) keep fingers that touch apart, so a finger
    only influences its neighbour through the web between them.

    Parameters
    ----------
    mesh : SkinMesh
        Vertices, faces and link labels.
    skeleton : Skeleton
        The placement the mesh was cut with (link widths).
    band : float
        Reach of each link into its neighbours, in units of its width; 0 = rigid (the
        paper). Between 0 and 3.

    Returns
    -------
    links : numpy.ndarray
        ``(V, K)`` int link indices, column 0 the vertex's own label (always its largest
        weight); ``K`` is the largest number of links acting on one vertex (at least 2).
        Unused slots repeat the label with weight 0.
    weights : numpy.ndarray
        ``(V, K)`` float, non-increasing along each row, summing to 1.
    """
    if not (np.isfinite(band) and 0.0 <= band <= 3.0):
        raise HandRigError(f"must be between 0 and 3; got {band!r}", where="surface_blend")
    v = mesh.vertices
    lab = np.asarray(mesh.labels, np.int64)
    n = len(v)
    if band == 0.0:
        links = np.column_stack([lab, lab])
        weights = np.zeros((n, 2))
        weights[:, 0] = 1.0
        return links, weights
    e = mesh_edges(mesh.faces)
    length = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    graph = coo_matrix((np.maximum(length, 1e-12), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    width = np.array([skeleton.link_width(link.name) for link in LINKS])
    raw = np.zeros((n, len(LINKS)))
    for li in range(len(LINKS)):
        src = np.where(lab == li)[0]
        if not len(src):
            continue
        # The narrower of the two links sets the reach (the carpus is as wide as the
        # hand: by its own width it would reach the fingers).
        reach = band * np.minimum(width[li], width[lab])
        d = dijkstra(graph, directed=False, indices=src, min_only=True,
                     limit=band * width[li])
        raw[:, li] = np.clip(1.0 - d / reach, 0.0, 1.0)
    raw[np.arange(n), lab] = 1.0  # own surface (also vertices no edge reaches)
    raw /= raw.sum(axis=1, keepdims=True)
    k = max(2, int((raw > 0).sum(axis=1).max()))
    # Own label first (strictly the largest: any other link is at least one edge away).
    order = np.argsort(-raw, axis=1, kind="stable")[:, :k]
    weights = np.take_along_axis(raw, order, axis=1)
    links = np.where(weights > 0, order, lab[:, None])
    return links.astype(np.int64), weights
