"""Platform removal and marker registration of the dorsal scan to the palmar one (§4.1).

The platform is the dominant flat surface at the bottom of a scan. Its plane is fitted
to the points around the most populated height, the noise is measured from the
residuals, and every point less than a threshold above the plane is removed (the
threshold is estimated from the noise unless given). The dorsal scan is then moved
into the palmar frame by the least-squares rigid transform of the markers seen in both
(Kabsch), with per-marker residuals; too few, duplicate or collinear markers, or a
residual above tolerance, are refused.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..errors import HandRigError

log = logging.getLogger(__name__)


@dataclass
class PlatformFit:
    """Result of :func:`remove_platform`.

    Attributes
    ----------
    points : numpy.ndarray
        ``(N, 3)`` points above the platform (the hand), metres.
    plane_normal : numpy.ndarray
        Unit normal of the platform, pointing up (towards the scanner).
    plane_offset : float
        Plane ``n . p = offset``.
    noise_m : float
        Robust standard deviation of the platform points.
    threshold_m : float
        Height above the plane below which points were removed.
    removed : int
        How many finite points were removed as platform.
    """

    points: np.ndarray
    plane_normal: np.ndarray
    plane_offset: float
    noise_m: float
    threshold_m: float
    removed: int


def remove_platform(cloud, threshold_m=None, where="scan"):
    """Remove the platform points from a scan.

    Parameters
    ----------
    cloud : numpy.ndarray
        ``(N, 3)`` finite points, metres, scanner looking down -Z.
    threshold_m : float, optional
        Height above the platform plane that separates it from the hand; default:
        estimated as ``max(1 mm, 6 sigma)`` of the platform noise.
    where : str
        Name of the scan in messages.

    Returns
    -------
    PlatformFit
    """
    p = np.asarray(cloud, dtype=np.float64)
    if len(p) < 100:
        raise HandRigError(f"only {len(p)} valid points; a range scan has thousands",
                           where=where)
    z = p[:, 2]
    bins = np.arange(z.min(), z.max() + 1e-3, 0.5e-3)
    if len(bins) < 2:
        raise HandRigError("no points above the platform (the scan is flat)", where=where)
    hist, edges = np.histogram(z, bins=bins)
    peak = int(np.argmax(hist))
    level = 0.5 * (edges[peak] + edges[peak + 1])
    near = p[np.abs(z - level) < 3e-3]
    near = near[:: max(1, len(near) // 20000)]  # a plane needs no more points than this
    # Least-squares plane z = a x + b y + c through the platform band, twice (trimmed).
    for _ in range(2):
        a_mat = np.column_stack([near[:, 0], near[:, 1], np.ones(len(near))])
        coef, *_ = np.linalg.lstsq(a_mat, near[:, 2], rcond=None)
        res = near[:, 2] - a_mat @ coef
        mad = np.median(np.abs(res - np.median(res)))
        sigma = max(1.4826 * mad, 1e-6)
        near = near[np.abs(res) < 4 * sigma]
    normal = np.array([-coef[0], -coef[1], 1.0])
    scale = np.linalg.norm(normal)
    normal /= scale
    offset = coef[2] / scale
    height = p @ normal - offset
    if threshold_m is None:
        threshold_m = max(1e-3, 6.0 * sigma)
    elif not (np.isfinite(threshold_m) and 0 <= threshold_m < 0.1):
        raise HandRigError(f"must be between 0 and 0.1 m; got {threshold_m!r}",
                           where="platform_threshold_m")
    keep = height > threshold_m
    if keep.sum() < 100:
        raise HandRigError(f"no points above the platform (only {int(keep.sum())} higher than "
                           f"{threshold_m * 1e3:.2f} mm)", where=where)
    log.info("%s: platform noise %.3f mm, threshold %.2f mm, removed %d points", where,
             sigma * 1e3, threshold_m * 1e3, int((~keep).sum()))
    return PlatformFit(p[keep], normal, float(offset), float(sigma), float(threshold_m),
                       int((~keep).sum()))


@dataclass
class Registration:
    """Rigid transform from the dorsal to the palmar frame.

    Attributes
    ----------
    matrix : numpy.ndarray
        ``(4, 4)``: ``p_palmar = matrix @ [p_dorsal, 1]``.
    residuals_m : numpy.ndarray
        ``(M,)`` per-marker distance after registration, NaN for unused markers.
    used : numpy.ndarray
        ``(M,)`` bool, markers seen in both scans.
    rms_m : float
        Root mean square of the used residuals.
    """

    matrix: np.ndarray
    residuals_m: np.ndarray
    used: np.ndarray
    rms_m: float

    def apply(self, pts):
        """Transform ``(N, 3)`` points.

        Parameters
        ----------
        pts : numpy.ndarray

        Returns
        -------
        numpy.ndarray
        """
        return pts @ self.matrix[:3, :3].T + self.matrix[:3, 3]


def kabsch(src, dst):
    """Least-squares rotation and translation with ``dst ~ R @ src + t``.

    Parameters
    ----------
    src, dst : numpy.ndarray
        ``(M, 3)`` matched points.

    Returns
    -------
    numpy.ndarray
        ``(4, 4)`` rigid transform (a proper rotation, det = +1).
    """
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    h = (src - cs).T @ (dst - cd)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = cd - rot @ cs
    return m


def register_markers(dorsal_markers, palmar_markers, tolerance_m=2e-3, min_spacing_m=2e-3):
    """Register the dorsal scan to the palmar one from their markers.

    Parameters
    ----------
    dorsal_markers, palmar_markers : numpy.ndarray
        ``(M, 3)`` in each scan's frame, same order; NaN rows = not seen.
    tolerance_m : float
        Largest accepted per-marker residual.
    min_spacing_m : float
        Markers closer than this to another are duplicates.

    Returns
    -------
    Registration
    """
    d = np.asarray(dorsal_markers, float)
    p = np.asarray(palmar_markers, float)
    if d.shape != p.shape:
        raise HandRigError(f"palmar scan has {len(p)} markers, dorsal scan {len(d)}; they "
                           "must list the same markers in the same order", where="markers")
    used = np.isfinite(d).all(axis=1) & np.isfinite(p).all(axis=1)
    if used.sum() < 3:
        raise HandRigError(f"only {int(used.sum())} markers are seen in both scans; need at "
                           "least 3", where="markers")
    for name, m in (("palmar", p), ("dorsal", d)):
        q = m[used]
        dist = np.linalg.norm(q[:, None] - q[None], axis=-1) + np.eye(len(q)) * 1e9
        i, j = np.unravel_index(np.argmin(dist), dist.shape)
        if dist[i, j] < min_spacing_m:
            ids = np.where(used)[0]
            raise HandRigError(f"markers {ids[i]} and {ids[j]} of the {name} scan are "
                               f"{dist[i, j] * 1e3:.2f} mm apart (duplicate)", where="markers")
        sv = np.linalg.svd(q - q.mean(axis=0), compute_uv=False)
        if sv[1] < 0.02 * sv[0] or sv[1] < 1e-3:
            raise HandRigError(f"the {name} markers are collinear: the rotation about their "
                               "line is undetermined", where="markers")
    m = kabsch(d[used], p[used])
    res = np.full(len(d), np.nan)
    res[used] = np.linalg.norm(d[used] @ m[:3, :3].T + m[:3, 3] - p[used], axis=1)
    rms = float(np.sqrt(np.mean(res[used] ** 2)))
    worst = int(np.nanargmax(res))
    if res[worst] > tolerance_m:
        raise HandRigError(f"marker {worst} residual {res[worst] * 1e3:.2f} mm exceeds the "
                           f"tolerance {tolerance_m * 1e3:.2f} mm (mislabelled marker or "
                           "markers in a different order?)", where="markers")
    log.info("registered dorsal to palmar: %d markers, RMS %.3f mm", int(used.sum()), rms * 1e3)
    return Registration(m, res, used, rms)
