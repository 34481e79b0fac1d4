"""Pictures of annotated samples: keypoints, bones and masks drawn with numpy.

Used by ``python -m hand_rig dataset --export preview`` (a contact sheet for checking a
dataset by eye). Images are float RGB arrays ``(H, W, 3)`` in 0..1, row 0 at the top.
Colours: visible keypoints green, occluded ones red, the bones between them light grey;
masks coloured by link id (:func:`mask_colours`).
"""

from __future__ import annotations

import colorsys

import numpy as np

from ..errors import HandRigError
from ..skeleton import KEYPOINT_NAMES, LINK_NAMES

VISIBLE_RGB = (0.10, 0.85, 0.25)
OCCLUDED_RGB = (0.95, 0.15, 0.15)
BONE_RGB = (0.92, 0.92, 0.92)


def keypoint_bones():
    """Pairs of keypoint indices joined by a bone (wrist to each digit, then along it).

    Returns
    -------
    list of tuple of int
        20 pairs for the 21 keypoints of SPEC §5.
    """
    pairs = []
    for i, name in enumerate(KEYPOINT_NAMES[1:], start=1):
        prev = KEYPOINT_NAMES[i - 1]
        same_digit = prev.split(".")[0] == name.split(".")[0]
        pairs.append((i - 1 if same_digit else 0, i))
    return pairs


def mask_colours():
    """RGB of each mask id: ``0`` black (background), ``k + 1`` a hue per link ``k``.

    Returns
    -------
    numpy.ndarray
        Shape ``(len(LINK_NAMES) + 1, 3)``.
    """
    n = len(LINK_NAMES)
    out = np.zeros((n + 1, 3))
    for k in range(n):
        out[k + 1] = colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.65, 0.95)
    return out


def colour_mask(ids):
    """A link-id mask as a colour picture.

    Parameters
    ----------
    ids : numpy.ndarray
        Shape ``(H, W)`` int mask values (``0`` .. ``len(LINK_NAMES)``).

    Returns
    -------
    numpy.ndarray
        Shape ``(H, W, 3)``.

    Raises
    ------
    HandRigError
        A value that is no link id.
    """
    ids = np.asarray(ids)
    bad = (ids < 0) | (ids > len(LINK_NAMES))
    if bad.any():
        raise HandRigError(f"mask value {int(ids[bad][0])} is no link id "
                           f"(0..{len(LINK_NAMES)})", where="mask")
    return mask_colours()[ids.astype(np.int64)]


def _stamp(img, rows, cols, rgb):
    h, w = img.shape[:2]
    ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    img[rows[ok], cols[ok]] = rgb


def draw_line(img, a, b, rgb, width=1.0):
    """Draw a segment from pixel position ``a`` to ``b`` (``(u, v)``) in place.

    Parameters
    ----------
    img : numpy.ndarray
        ``(H, W, 3)``.
    a, b : array_like
        ``(u, v)`` end points, pixels (top-left origin, pixel centres at ``+0.5``).
    rgb : tuple of float
    width : float
        Line width in pixels.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = int(np.ceil(np.hypot(*(b - a)) * 2)) + 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    p = a + t * (b - a)
    r = max(0, int(np.ceil(width / 2 - 0.5)))
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            _stamp(img, np.floor(p[:, 1]).astype(int) + dy, np.floor(p[:, 0]).astype(int) + dx,
                   rgb)


def draw_disc(img, centre, radius, rgb):
    """Fill a disc of ``radius`` pixels around ``centre`` (``(u, v)``) in place."""
    u, v = float(centre[0]), float(centre[1])
    r = int(np.ceil(radius))
    rows, cols = np.mgrid[int(np.floor(v)) - r:int(np.floor(v)) + r + 1,
                          int(np.floor(u)) - r:int(np.floor(u)) + r + 1]
    inside = (cols + 0.5 - u) ** 2 + (rows + 0.5 - v) ** 2 <= radius ** 2
    _stamp(img, rows[inside], cols[inside], rgb)


def draw_keypoints(img, uv, visible, radius=2.5, width=1.0):
    """Draw the hand's bones and keypoints onto an image in place.

    Parameters
    ----------
    img : numpy.ndarray
        ``(H, W, 3)`` float RGB.
    uv : array_like
        ``(21, 2)`` pixel positions of the keypoints in ``img``.
    visible : sequence of bool or None
        Visibility flags; ``None`` (not rendered) draws every keypoint as visible.
    radius : float
        Keypoint disc radius, pixels.
    width : float
        Bone line width, pixels.

    Returns
    -------
    numpy.ndarray
        ``img``.
    """
    uv = np.asarray(uv, float)
    if uv.shape != (len(KEYPOINT_NAMES), 2):
        raise HandRigError(f"expected {len(KEYPOINT_NAMES)} keypoints of [u, v]; got an "
                           f"array of shape {uv.shape}", where="keypoints_px")
    vis = [True] * len(uv) if visible is None else [bool(x) for x in visible]
    finite = np.isfinite(uv).all(axis=1)
    for i, j in keypoint_bones():
        if finite[i] and finite[j]:
            draw_line(img, uv[i], uv[j], BONE_RGB, width)
    for k in np.argsort(vis, kind="stable"):  # occluded first: visible ones stay on top
        if finite[k]:
            draw_disc(img, uv[k], radius, VISIBLE_RGB if vis[k] else OCCLUDED_RGB)
    return img


def resize_nearest(img, size):
    """Nearest-neighbour resample of ``(H, W, C)`` to ``size`` ``(h, w)``."""
    h, w = img.shape[:2]
    rows = np.arange(size[0]) * h // size[0]
    cols = np.arange(size[1]) * w // size[1]
    return img[rows][:, cols]


def sample_tiles(image, annotation, tile, mask=None):
    """One sample as tiles: the image with its keypoints, and the coloured mask if any.

    Parameters
    ----------
    image : numpy.ndarray
        ``(H, W, 3)`` the rendered image.
    annotation : dict
        Its annotation (``keypoints_px``, ``visible``).
    tile : int
        Tile size in pixels (the image is resampled, the keypoints scaled with it).
    mask : numpy.ndarray, optional
        ``(H, W)`` link ids.

    Returns
    -------
    list of numpy.ndarray
        ``(tile, tile, 3)`` each.
    """
    h, w = image.shape[:2]
    scale = np.array([tile / w, tile / h])
    big = resize_nearest(np.asarray(image, float)[..., :3], (tile, tile)).copy()
    uv = np.asarray(annotation["keypoints_px"], float) * scale
    r = max(1.5, tile / 60)
    draw_keypoints(big, uv, annotation.get("visible"), radius=r, width=max(1.0, tile / 160))
    out = [big]
    if mask is not None:
        out.append(resize_nearest(colour_mask(mask), (tile, tile)))
    return out


def contact_sheet(tiles, columns, gap=2, background=(1.0, 1.0, 1.0)):
    """Tile pictures of one size into a sheet, left to right, top to bottom.

    Parameters
    ----------
    tiles : list of numpy.ndarray
        ``(t, t, 3)`` each.
    columns : int
    gap : int
        Pixels between tiles.
    background : tuple of float

    Returns
    -------
    numpy.ndarray
        ``(H, W, 3)``.
    """
    if not tiles:
        raise HandRigError("nothing to show", where="tiles")
    t = tiles[0].shape[0]
    columns = max(1, min(columns, len(tiles)))
    rows = -(-len(tiles) // columns)
    sheet = np.empty((rows * t + (rows - 1) * gap, columns * t + (columns - 1) * gap, 3))
    sheet[:] = background
    for k, tl in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * (t + gap):r * (t + gap) + t, c * (t + gap):c * (t + gap) + t] = tl[..., :3]
    return sheet
