"""Keypoint visibility (self-occlusion) from a depth pass: pure numpy."""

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
