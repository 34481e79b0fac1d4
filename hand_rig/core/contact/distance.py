"""Distances between the capsule proxies of a posed hand, and their joint-angle gradients.

:class:`ProxyKinematics` holds, for one :class:`~.proxies.HandProxies`, the tree laid out
as five digit chains of four links (the thumb's padded with a fixed link). Arrays keep the
posture batch on their last axis and the 3-D components on their first (``(3, ..., N)``),
so every product below is a handful of element-wise numpy operations whatever ``N`` is.
The capsules are posed with the wrist at rest (contact does not depend on it).

The gradient of a pair's gap ``d = |p_a - p_b| - r_a - r_b`` (``p_a``, ``p_b`` the closest
points of the two segments, ``n`` the unit vector from ``p_b`` to ``p_a``) is, by the
envelope theorem, ``n . (dp_a/dtheta - dp_b/dtheta)`` with the closest points held on
their links. A joint rotating about a unit axis ``u`` through ``o`` moves a point ``p``
of a link below it by ``u x (p - o)`` per radian, so each DOF's part is the product of its
twist ``(u, -u x o)`` with the pair's wrench ``(p x n, n)`` (Plücker coordinates).
"""

from __future__ import annotations

import math

import numpy as np

from ..skeleton import DIGITS, DOF_LINK, DOF_NAMES, LINKS
from .proxies import CONTACT_PAIRS, PROXY_LINKS

_N = len(DOF_NAMES)
_SLOTS = 4
_DEG = math.pi / 180.0


def _chains():
    """Link index per (digit, slot), -1 where the thumb's chain is padded."""
    out = np.full((len(DIGITS), _SLOTS), -1, dtype=np.int64)
    for d, digit in enumerate(DIGITS):
        chain = [i for i, link in enumerate(LINKS) if link.digit == digit]
        out[d, :len(chain)] = chain
    return out


_CHAIN = _chains()
_SLOT_OF = {int(i): (d, s) for (d, s), i in np.ndenumerate(_CHAIN) if i >= 0}


def _dot(a, b):
    return np.einsum("i...,i...->...", a, b)  # (a * b).sum(axis=0), bit for bit


def _cross(a, b):
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _unit_clip(x):
    return np.minimum(np.maximum(x, 0.0), 1.0)


def segment_closest(p1, q1, p2, q2):
    """Closest points of segment pairs ``p1 q1`` and ``p2 q2`` (Ericson's method, exact).

    Segments must have a length (> 1e-12 m; proxies are built so).

    Parameters
    ----------
    p1, q1, p2, q2 : numpy.ndarray
        Shape ``(3, ...)``: components first.

    Returns
    -------
    c1, c2 : numpy.ndarray
        Shape ``(3, ...)``: the closest point on each segment.
    """
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = _dot(d1, d1)
    e = _dot(d2, d2)
    f = _dot(d2, r)
    c = _dot(d1, r)
    b = _dot(d1, d2)
    # Parallel segments (denominator ~0): any s is as good; the huge quotient clips to
    # an end, and the two clamped updates below settle the pair.
    denom = np.maximum(a * e - b * b, 1e-300)
    s = _unit_clip((b * f - c * e) / denom)
    t = _unit_clip((b * s + f) / e)
    s = _unit_clip((b * t - c) / a)
    return p1 + s * d1, p2 + t * d2


class Pose:
    """World frames of the digit chains for a batch of postures.

    Attributes
    ----------
    rot : numpy.ndarray
        Shape ``(3, 3, 5, 4, N)``: rotation of each (digit, slot) link.
    org : numpy.ndarray
        Shape ``(3, 5, 4, N)``: its head (joint centre).
    sx, cx : numpy.ndarray
        Shape ``(5, 4, N)``: sine and cosine of each link's flexion angle.
    """

    __slots__ = ("rot", "org", "sx", "cx")

    def __init__(self, rot, org, sx, cx):
        self.rot, self.org, self.sx, self.cx = rot, org, sx, cx


class ProxyKinematics:
    """Posed capsules, pair gaps and gradients for one set of proxies.

    Parameters
    ----------
    proxies : HandProxies
    """

    def __init__(self, proxies):
        self.proxies = proxies
        sk = proxies.skeleton
        n_d = len(DIGITS)
        off = np.tile(np.eye(4), (n_d, _SLOTS, 1, 1))
        carpus = sk.offsets[0]  # world frame of the carpus with the wrist at rest
        for (d, s), i in np.ndenumerate(_CHAIN):
            if i >= 0:
                off[d, s] = carpus @ sk.offsets[i] if s == 0 else sk.offsets[i]
        # (3, 3, 1, 5, 4, 1) for the broadcast product with B, and (3, 5, 4, 1).
        self.off_rot = np.moveaxis(off[:, :, :3, :3], (2, 3), (0, 1))[:, :, None, ..., None]
        self.off_t = np.moveaxis(off[:, :, :3, 3], 2, 0)[..., None]
        self.off_rot3 = np.ascontiguousarray(self.off_rot[:, :, 0, ..., 0])  # (3, 3, 5, 4)
        # DOF index per (digit, slot) and axis; _N = "none" (a zero appended to theta).
        flex = np.full((n_d, _SLOTS), _N, dtype=np.int64)
        abd = np.full((n_d, _SLOTS), _N, dtype=np.int64)
        signs = np.asarray(sk.abd_signs)
        sign = np.ones((n_d, _SLOTS))
        for k, name in enumerate(DOF_NAMES):
            d, s = _SLOT_OF[int(DOF_LINK[k])]
            if name.endswith(".flex"):
                flex[d, s] = k
            else:
                abd[d, s] = k
                sign[d, s] = signs[k]
        self.flex_idx, self.abd_idx = flex, abd
        self.abd_scale = (sign * _DEG)[..., None]
        self.dof_digit = np.array([_SLOT_OF[int(DOF_LINK[k])][0] for k in range(_N)])
        self.dof_slot = np.array([_SLOT_OF[int(DOF_LINK[k])][1] for k in range(_N)])
        self.dof_is_flex = np.array([n.endswith(".flex") for n in DOF_NAMES])
        self.dof_scale = (np.where(self.dof_is_flex, 1.0, signs) * _DEG)[:, None]
        cap = np.array([_SLOT_OF[i] for i in PROXY_LINKS])
        self.cap_digit, self.cap_slot = cap[:, 0], cap[:, 1]
        # Local ends (3, P, 2, 1) and the capsules' middles (3, P, 1).
        self.cap_local = np.stack([proxies.head_local, proxies.tail_local], axis=1).transpose(
            2, 0, 1)[..., None]
        self.pair_a, self.pair_b = CONTACT_PAIRS[:, 0], CONTACT_PAIRS[:, 1]
        self.n_pairs = len(CONTACT_PAIRS)
        self.reach = (proxies.radius[self.pair_a] + proxies.radius[self.pair_b]
                      + proxies.clearance_m)
        half = 0.5 * np.linalg.norm(proxies.tail_local - proxies.head_local, axis=1)
        self.sphere_reach = half[self.pair_a] + half[self.pair_b] + self.reach

        def moves(c):
            return ((self.dof_digit[None, :] == self.cap_digit[c][:, None])
                    & (self.dof_slot[None, :] <= self.cap_slot[c][:, None]))

        #: (K, 25) bool: the DOFs that move each side of each pair.
        self.moves_a = moves(self.pair_a)
        self.moves_b = moves(self.pair_b)
        self.pair_dofs = self.moves_a | self.moves_b
        self.pair_digit_a = self.cap_digit[self.pair_a]
        self.pair_digit_b = self.cap_digit[self.pair_b]

        # The same tree as 4x4 frames for one posture at a time (fewer, larger calls).
        self.off4 = off
        self.cap_local4 = np.ones((len(PROXY_LINKS), 4, 2))
        self.cap_local4[:, :3, 0] = proxies.head_local
        self.cap_local4[:, :3, 1] = proxies.tail_local
        self._b4 = np.zeros((n_d, _SLOTS, 4, 4))
        self._b4[..., 3, 3] = 1.0
        self._tp = np.zeros(_N + 1)
        self._angle_idx = np.stack([flex, abd])
        self._angle_scale = np.stack([np.full((n_d, _SLOTS), _DEG), sign * _DEG])

    # -- forward kinematics ------------------------------------------------------------
    def pose(self, theta):
        """Frames of every digit link for postures.

        Parameters
        ----------
        theta : numpy.ndarray
            Shape ``(N, 25)`` joint angles, degrees.

        Returns
        -------
        Pose
        """
        n = theta.shape[0]
        tp = np.zeros((_N + 1, n))
        tp[:_N] = theta.T
        x = tp[self.flex_idx] * _DEG  # (5, 4, N)
        z = tp[self.abd_idx] * self.abd_scale
        cx, sx, cz, sz = np.cos(x), np.sin(x), np.cos(z), np.sin(z)
        b = np.empty((3, 3) + x.shape)
        b[0, 0] = cz
        b[0, 1] = -sz * cx
        b[0, 2] = sz * sx
        b[1, 0] = sz
        b[1, 1] = cz * cx
        b[1, 2] = -cz * sx
        b[2, 0] = 0.0
        b[2, 1] = sx
        b[2, 2] = cx
        rot = np.einsum("ijds,jkdsn->ikdsn", self.off_rot3, b)  # local, (3, 3, 5, 4, N)
        org = np.broadcast_to(self.off_t, (3,) + x.shape).copy()
        for s in range(1, _SLOTS):
            prev = rot[:, :, :, s - 1]
            org[:, :, s] = org[:, :, s - 1] + np.einsum("ijdn,jdn->idn", prev, org[:, :, s])
            rot[:, :, :, s] = np.einsum("ijdn,jkdn->ikdn", prev, rot[:, :, :, s])
        return Pose(rot, org, sx, cx)

    def gaps_one(self, theta):
        """Gaps of every pair for one posture, shape ``(K,)`` (same as :meth:`gaps`).

        Parameters
        ----------
        theta : numpy.ndarray
            Shape ``(25,)`` degrees.

        Returns
        -------
        numpy.ndarray
        """
        tp = self._tp
        tp[:_N] = theta
        ang = tp[self._angle_idx] * self._angle_scale  # (2, 5, 4): flexion, abduction
        c, s = np.cos(ang), np.sin(ang)
        cx, cz = c
        sx, sz = s
        b = self._b4
        b[..., 0, 0] = cz
        b[..., 1, 0] = sz
        b[..., 2, 1] = sx
        b[..., 2, 2] = cx
        b[..., 0, 1] = -sz * cx
        b[..., 0, 2] = sz * sx
        b[..., 1, 1] = cz * cx
        b[..., 1, 2] = -cz * sx
        w = np.matmul(self.off4, b)
        for k in range(1, _SLOTS):
            w[:, k] = np.matmul(w[:, k - 1], w[:, k])
        e = np.matmul(w[self.cap_digit, self.cap_slot, :3], self.cap_local4)  # (P, 3, 2)
        a = e[self.pair_a].transpose(1, 0, 2)
        bb = e[self.pair_b].transpose(1, 0, 2)
        pa, pb = segment_closest(a[..., 0], a[..., 1], bb[..., 0], bb[..., 1])
        diff = pa - pb
        return np.sqrt(_dot(diff, diff)) - self.reach

    def ends(self, pose):
        """World segment ends of every capsule, shape ``(3, P, 2, N)``.

        Parameters
        ----------
        pose : Pose

        Returns
        -------
        numpy.ndarray
        """
        r = pose.rot[:, :, self.cap_digit, self.cap_slot]  # (3, 3, P, N)
        o = pose.org[:, self.cap_digit, self.cap_slot]  # (3, P, N)
        return np.einsum("ijpn,jpe->ipen", r, self.cap_local[..., 0]) + o[:, :, None]

    def pair_gaps(self, ends, pairs=None, rows=None):
        """Signed gaps (negative: overlap) and closest points of pairs.

        Parameters
        ----------
        ends : numpy.ndarray
            From :meth:`ends`.
        pairs, rows : numpy.ndarray, optional
            Shape ``(M,)``: evaluate only these (pair, posture) entries; default every
            pair of every posture.

        Returns
        -------
        gap : numpy.ndarray
            Shape ``(K, N)`` (or ``(M,)``) metres: distance between the capsule surfaces
            minus the clearance.
        pa, pb : numpy.ndarray
            Shape ``(3, K, N)`` (or ``(3, M)``): closest points of the two axes.
        """
        if pairs is None:
            a = ends[:, self.pair_a]
            b = ends[:, self.pair_b]
            reach = self.reach[:, None]
        else:
            # Advanced indices around a slice put M first: (M, 3, 2) -> (3, M, 2).
            a = ends[:, self.pair_a[pairs], :, rows].transpose(1, 0, 2)
            b = ends[:, self.pair_b[pairs], :, rows].transpose(1, 0, 2)
            reach = self.reach[pairs]
        pa, pb = segment_closest(a[:, :, 0], a[:, :, 1], b[:, :, 0], b[:, :, 1])
        diff = pa - pb
        return np.sqrt(_dot(diff, diff)) - reach, pa, pb

    def floor_gaps(self, ends, floor):
        """Pair gaps, exact where they may be below ``floor``; a lower bound elsewhere.

        The segments lie in the spheres about their middles (radius the half length), so
        ``|c_a - c_b| - (sphere reach)`` bounds a gap from below; only pairs whose bound is
        below ``floor`` (plus a nanometre for rounding) get the exact segment distance, the
        same numbers :meth:`pair_gaps` gives them. Every value below ``floor`` is exact and
        every other value is at least ``floor``.

        Parameters
        ----------
        ends : numpy.ndarray
            From :meth:`ends`, shape ``(3, P, 2, N)``.
        floor : float
            Metres.

        Returns
        -------
        numpy.ndarray
            Shape ``(K, N)`` metres.
        """
        mid = ends[:, :, 0] + ends[:, :, 1]  # twice the middles, (3, P, N)
        dc = mid[:, self.pair_a] - mid[:, self.pair_b]
        gap = 0.5 * np.sqrt(_dot(dc, dc)) - self.sphere_reach[:, None]
        kk, nn = np.nonzero(gap < floor + 1e-9)
        if kk.size:
            gap[kk, nn] = self.pair_gaps(ends, kk, nn)[0]
        return gap

    def gaps(self, theta):
        """Gaps of every pair for postures, shape ``(N, K)`` (see :meth:`pair_gaps`).

        Parameters
        ----------
        theta : numpy.ndarray
            Shape ``(N, 25)`` degrees.

        Returns
        -------
        numpy.ndarray
        """
        return self.pair_gaps(self.ends(self.pose(np.atleast_2d(theta))))[0].T

    def twists(self, pose):
        """Per-degree twist ``(u, -u x o)`` of every DOF, shape ``(6, 25, N)``.

        Parameters
        ----------
        pose : Pose

        Returns
        -------
        numpy.ndarray
        """
        r = pose.rot[:, :, self.dof_digit, self.dof_slot]  # (3, 3, 25, N)
        sx = pose.sx[self.dof_digit, self.dof_slot]
        cx = pose.cx[self.dof_digit, self.dof_slot]
        abd = r[:, 1] * sx + r[:, 2] * cx
        u = np.where(self.dof_is_flex[:, None], r[:, 0], abd) * self.dof_scale
        o = pose.org[:, self.dof_digit, self.dof_slot]
        return np.concatenate([u, -_cross(u, o)])

    def gradients(self, twists, pairs, rows, pa, pb, dofs=None):
        """Gradients of pair gaps with respect to the 25 angles (metres per degree).

        Parameters
        ----------
        twists : numpy.ndarray
            Shape ``(6, 25, N)`` from :meth:`twists`.
        pairs, rows : numpy.ndarray
            Shape ``(M,)``: pair and posture of each gap.
        pa, pb : numpy.ndarray
            Shape ``(3, M)``: their closest points.
        dofs : numpy.ndarray, optional
            Only these DOF columns (default all 25).

        Returns
        -------
        numpy.ndarray
            Shape ``(M, 25)`` (or ``(M, len(dofs))``).
        """
        diff = pa - pb
        dist = np.sqrt(_dot(diff, diff))
        n = diff / np.where(dist > 1e-12, dist, 1.0)
        wa = np.concatenate([_cross(pa, n), n])  # (6, M)
        wb = np.concatenate([_cross(pb, n), n])
        if dofs is not None and len(dofs) == _N:
            dofs = None  # every DOF (sorted free DOFs, nothing pinned): no gather
        cols = slice(None) if dofs is None else dofs
        t = (twists if dofs is None else twists[:, dofs])[:, :, rows]  # (6, D, M)
        ga = np.einsum("dkm,dm->mk", t, wa)
        gb = np.einsum("dkm,dm->mk", t, wb)
        return (np.where(self.moves_a[pairs][:, cols], ga, 0.0)
                - np.where(self.moves_b[pairs][:, cols], gb, 0.0))

    def pair_names(self, k):
        """Digit names of pair ``k``.

        Parameters
        ----------
        k : int

        Returns
        -------
        tuple of str
        """
        return DIGITS[self.pair_digit_a[k]], DIGITS[self.pair_digit_b[k]]
