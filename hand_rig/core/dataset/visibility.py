"""Keypoint visibility (self-occlusion) from a depth pass: pure numpy.

The depth seen at a keypoint's pixel comes either from the rendered depth pass
(:func:`visibility`, :func:`visible_at`) or, without rendering one, from the posed
skin's triangles (:func:`raster_depth`: the same depth a rasteriser writes at the pixel
centre, checked against Blender's depth pass in the tests).
"""

from __future__ import annotations

import numpy as np

from ..skeleton import KEYPOINT_NAMES, LINKS


def visibility(xyz_cam, uv, depth, tolerance_m):
    """Keypoint visibility against a depth pass.

    A keypoint (a joint centre, inside the skin) is visible when it projects into the
    image and the surface seen at its pixel is no more than ``tolerance_m`` in front
    of it (the flesh around the joint); anything nearer is another part of the hand
    occluding it.

    Parameters
    ----------
    xyz_cam : numpy.ndarray
        Shape ``(K, 3)`` OpenCV camera coordinates (``z`` = planar depth).
    uv : numpy.ndarray
        Shape ``(K, 2)`` pixels (top-left origin).
    depth : numpy.ndarray
        Shape ``(H, W)`` planar depth, row 0 at the top.
    tolerance_m : numpy.ndarray
        Shape ``(K,)``.

    Returns
    -------
    numpy.ndarray
        Shape ``(K,)`` bool.

    See Also
    --------
    depth_pixels, visible_at : the same test in two steps, for a caller that reads only
        the depth at the keypoints' pixels.
    """
    ok, row, col = depth_pixels(xyz_cam, uv, depth.shape)
    return visible_at(xyz_cam, ok, depth[row, col], tolerance_m)


def depth_pixels(xyz_cam, uv, shape):
    """The depth-pass pixel of each keypoint and whether it can be visible at all.

    Parameters
    ----------
    xyz_cam : numpy.ndarray
        Shape ``(K, 3)`` OpenCV camera coordinates.
    uv : numpy.ndarray
        Shape ``(K, 2)`` pixels (top-left origin).
    shape : tuple of int
        ``(H, W)`` of the depth pass.

    Returns
    -------
    ok : numpy.ndarray
        Shape ``(K,)`` bool: in front of the camera and inside the image.
    row, col : numpy.ndarray
        Shape ``(K,)`` int: the pixel holding the keypoint (clipped into the image for the
        others, whose depth does not matter).
    """
    h, w = shape
    z = xyz_cam[:, 2]
    ok = np.isfinite(uv).all(axis=1) & (z > 0)
    col = np.clip(np.floor(np.nan_to_num(uv[:, 0])).astype(int), 0, w - 1)
    row = np.clip(np.floor(np.nan_to_num(uv[:, 1])).astype(int), 0, h - 1)
    ok &= (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    return ok, row, col


def visible_at(xyz_cam, ok, seen, tolerance_m):
    """Visibility from the depth seen at each keypoint's pixel (see :func:`visibility`).

    Parameters
    ----------
    xyz_cam : numpy.ndarray
        Shape ``(K, 3)`` OpenCV camera coordinates.
    ok : numpy.ndarray
        Shape ``(K,)`` bool, from :func:`depth_pixels`.
    seen : numpy.ndarray
        Shape ``(K,)`` depth pass at the pixels of :func:`depth_pixels`.
    tolerance_m : numpy.ndarray
        Shape ``(K,)``.

    Returns
    -------
    numpy.ndarray
        Shape ``(K,)`` bool.
    """
    return ok & (seen >= xyz_cam[:, 2] - tolerance_m)


def pixel_centres(row, col):
    """Image-plane coordinates ``(u, v)`` of pixel centres.

    Parameters
    ----------
    row, col : numpy.ndarray
        Shape ``(K,)`` int.

    Returns
    -------
    numpy.ndarray
        Shape ``(K, 2)``.
    """
    return np.column_stack([np.asarray(col, np.float64) + 0.5,
                            np.asarray(row, np.float64) + 0.5])


def raster_depth(query_uv, uv, z, triangles, near=1e-6):
    """Planar depth of the nearest triangle covering each query point.

    What a rasteriser's depth buffer holds at those image points: for each point,
    the smallest perspective-correct depth (``1/z`` interpolated linearly on the image
    plane) over the triangles that contain it, edges included. Triangles with a corner
    at or behind ``near`` are left out (the camera is outside the hand).

    Parameters
    ----------
    query_uv : numpy.ndarray
        Shape ``(K, 2)`` image points, pixels (e.g. :func:`pixel_centres`).
    uv : numpy.ndarray
        Shape ``(V, 2)`` projected mesh vertices, pixels.
    z : numpy.ndarray
        Shape ``(V,)`` planar depth of the vertices.
    triangles : numpy.ndarray
        Shape ``(F, 3)`` int vertex indices.
    near : float
        Smallest depth kept.

    Returns
    -------
    numpy.ndarray
        Shape ``(K,)``; ``inf`` where no triangle covers the point.
    """
    q = np.asarray(query_uv, np.float64).reshape(-1, 2)
    out = np.full(len(q), np.inf)
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    z = np.asarray(z, np.float64).reshape(-1)
    t = np.asarray(triangles).reshape(-1, 3)
    if not len(q) or not len(t):
        return out
    front = _min3(z[t]) > near
    if not front.all():
        t = t[front]
    # Pairs (point, triangle) whose bounding boxes overlap: the points sorted by u, each
    # triangle's u range found by binary search, then the v range checked per pair.
    # Only the pairs' corners are gathered in full.
    ut = uv[:, 0][t]
    order = np.argsort(q[:, 0], kind="stable")
    qu = q[order, 0]
    lo = np.searchsorted(qu, _min3(ut), side="left")
    cnt = np.searchsorted(qu, _max3(ut), side="right") - lo
    total = int(cnt.sum())
    if not total:
        return out
    first = np.cumsum(cnt) - cnt
    k = order[np.arange(total) - np.repeat(first - lo, cnt)]
    tp = t[np.repeat(np.arange(len(cnt)), cnt)]
    vt = uv[:, 1][tp]
    qv = q[k, 1]
    keep = (qv >= _min3(vt)) & (qv <= _max3(vt))
    tp, k = tp[keep], k[keep]
    a, b, c = uv[tp[:, 0]], uv[tp[:, 1]], uv[tp[:, 2]]
    e1, e2, d = b - a, c - a, q[k] - a
    den = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
    ok = den != 0.0  # a triangle seen edge-on covers no area
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = (d[:, 0] * e2[:, 1] - e2[:, 0] * d[:, 1]) / den
        l2 = (e1[:, 0] * d[:, 1] - d[:, 0] * e1[:, 1]) / den
    l0 = 1.0 - l1 - l2
    ok &= (l0 >= 0.0) & (l1 >= 0.0) & (l2 >= 0.0)
    if not ok.any():
        return out
    iz = 1.0 / z[tp[ok]]
    depth = 1.0 / (l0[ok] * iz[:, 0] + l1[ok] * iz[:, 1] + l2[ok] * iz[:, 2])
    np.minimum.at(out, k[ok], depth)
    return out


def _min3(a):
    # Element-wise over the 3 columns: several times faster than a.min(axis=1) there.
    return np.minimum(np.minimum(a[:, 0], a[:, 1]), a[:, 2])


def _max3(a):
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])


def keypoint_tolerance(skeleton, scale=1.0):
    """Per-keypoint depth tolerance: the widest link at the keypoint (metres).

    Parameters
    ----------
    skeleton : Skeleton
    scale : float
        Object scale of the hand.

    Returns
    -------
    numpy.ndarray
        Shape ``(21,)``.
    """
    widths = {}
    for link in LINKS:
        wdt = skeleton.link_width(link.name)
        for p in (link.head, link.tail):
            widths[p] = max(widths.get(p, 0.0), wdt)
    return scale * np.array([widths[n] for n in KEYPOINT_NAMES])
