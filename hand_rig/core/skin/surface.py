"""A procedural hand surface: smoothly blended tapered capsules per link plus a palm.

This is the stand-in for the paper's plaster replica (§4.1). The surface is the zero
level set of a signed distance bound ``f(p)`` (negative inside) built from one tapered,
optionally flattened capsule per link of a :class:`~hand_rig.core.skeleton.Skeleton`.
The palm is the smooth union of the carpus and the five metacarpal capsules; each
digit's chain is blended with the palm, but neighbouring digits are combined with a
hard minimum so that fingers stay apart. A short forearm stub is cut flat proximal
of the wrist (the replica ends there).

The ground-truth link label of a surface point is the link whose own capsule is
closest (smallest capsule distance), which is how the generator "knows" which link
each part of the replica belongs to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import HandRigError
from ..skeleton import DIGITS, LINK_NAMES, LINKS, POINT_NAMES

#: Index of the carpus link.
CARPUS = LINK_NAMES.index("carpus")


@dataclass(frozen=True)
class HandSurface:
    """Parameters of the procedural hand surface; everything in metres.

    Attributes
    ----------
    heads, tails : numpy.ndarray
        Shape ``(P, 3)``: capsule segment ends (one primitive per link, plus the forearm
        stub as primitive ``P - 1``, labelled carpus).
    r_head, r_tail : numpy.ndarray
        Shape ``(P,)``: capsule radius at each end (linear taper in between).
    flat_axis : numpy.ndarray
        Shape ``(P, 3)``: unit direction squashed by ``flat`` (the palm normal).
    flat : numpy.ndarray
        Shape ``(P,)``: thickness factor along ``flat_axis`` (1 = round).
    group : numpy.ndarray
        Shape ``(P,)`` int: 0 = palm, ``1 + digit index`` = that digit's free links.
    label : numpy.ndarray
        Shape ``(P,)`` int: link index (``LINK_NAMES``) of each primitive.
    blend_palm, blend_digit : float
        Smooth-union radii (palm with digits; links of one digit).
    cut_point, cut_normal : numpy.ndarray
        The wrist cut: points with ``(p - cut_point) . cut_normal < 0`` are removed.
    """

    heads: np.ndarray
    tails: np.ndarray
    r_head: np.ndarray
    r_tail: np.ndarray
    flat_axis: np.ndarray
    flat: np.ndarray
    group: np.ndarray
    label: np.ndarray
    blend_palm: float
    blend_digit: float
    cut_point: np.ndarray
    cut_normal: np.ndarray

    # -- construction ---------------------------------------------------------------
    @classmethod
    def from_skeleton(cls, skeleton, *, thickness=1.0, width=1.0, palm_flat=0.55,
                      blend_mm=9.0, stub_mm=18.0):
        """Build the surface around a skeleton (in the skeleton's own frame).

        Parameters
        ----------
        skeleton : Skeleton
            Joint centres and palm normal; widths come from ``Skeleton.link_width``.
        thickness : float
            Scale on the dorso-palmar thickness of every link.
        width : float
            Scale on every link radius.
        palm_flat : float
            Thickness of the palm capsules relative to their width.
        blend_mm : float
            Smooth-union radius between the palm and the digits, millimetres.
        stub_mm : float
            Length of the forearm stub kept proximal of the wrist, millimetres.

        Returns
        -------
        HandSurface
        """
        idx = {n: i for i, n in enumerate(POINT_NAMES)}
        pts = skeleton.points
        n = skeleton.palm_normal
        heads, tails, rh, rt, flat, group, label = [], [], [], [], [], [], []
        for i, link in enumerate(LINKS):
            h, t = pts[idx[link.head]], pts[idx[link.tail]]
            w = 0.5 * skeleton.link_width(link.name) * width
            seg = link.name.partition(".")[2]
            children = [c for c in LINKS if c.parent == i]
            if link.name == "carpus":
                # The carpus: a broad, flat capsule from the wrist to the CMC line.
                heads.append(h)
                tails.append(t)
                rh.append(0.30 * skeleton.hand_breadth * width)
                rt.append(0.32 * skeleton.hand_breadth * width)
                flat.append(palm_flat * thickness)
                group.append(0)
                label.append(i)
                continue
            if seg == "metacarpal":
                flat.append(palm_flat * thickness if link.digit != "thumb" else 0.9 * thickness)
                group.append(0)
                tail_r = 0.5 * skeleton.link_width(f"{link.digit}.proximal") * width
                heads.append(h)
                tails.append(t)
                rh.append(w * (1.15 if link.digit != "thumb" else 1.0))
                rt.append(max(w, tail_r * 1.08))
            else:
                flat.append(0.88 * thickness)
                group.append(1 + DIGITS.index(link.digit))
                if children:
                    nxt = 0.5 * skeleton.link_width(children[0].name) * width
                    tip = t
                else:
                    nxt = 0.82 * w
                    # The bone's tail is the fingertip: end the capsule short of it.
                    tip = t - (t - h) / np.linalg.norm(t - h) * nxt * 0.9
                heads.append(h)
                tails.append(tip)
                rh.append(w)
                rt.append(nxt)
            label.append(i)
        # Forearm stub: a flat capsule running proximally from the wrist.
        wrist = pts[idx["wrist"]]
        distal = pts[idx["middle.cmc"]] - wrist
        distal = distal / np.linalg.norm(distal)
        stub = stub_mm * 1e-3
        heads.append(wrist - distal * (stub + 0.02))
        tails.append(wrist + distal * 0.01)
        rh.append(0.29 * skeleton.hand_breadth * width)
        rt.append(0.30 * skeleton.hand_breadth * width)
        flat.append(0.62 * thickness)
        group.append(0)
        label.append(CARPUS)
        p = len(heads)
        return cls(np.array(heads), np.array(tails), np.array(rh), np.array(rt),
                   np.tile(n, (p, 1)), np.array(flat), np.array(group, dtype=np.int64),
                   np.array(label, dtype=np.int64), float(blend_mm) * 1e-3,
                   0.35 * float(blend_mm) * 1e-3, wrist - distal * stub, distal.copy())

    def transformed(self, rot, trans):
        """The same surface moved by the rigid motion ``p -> rot @ p + trans``.

        Parameters
        ----------
        rot : numpy.ndarray
            Shape ``(3, 3)`` rotation.
        trans : numpy.ndarray
            Shape ``(3,)`` translation, metres.

        Returns
        -------
        HandSurface
        """
        rot, trans = np.asarray(rot, float), np.asarray(trans, float)
        return HandSurface(self.heads @ rot.T + trans, self.tails @ rot.T + trans, self.r_head,
                           self.r_tail, self.flat_axis @ rot.T, self.flat, self.group,
                           self.label, self.blend_palm, self.blend_digit,
                           rot @ self.cut_point + trans, rot @ self.cut_normal)

    # -- serialisation ------------------------------------------------------------------
    def to_arrays(self):
        """Flat dict of arrays (for an NPZ file), keys prefixed ``surf_``.

        Returns
        -------
        dict
        """
        return {f"surf_{k}": np.asarray(getattr(self, k)) for k in self.__dataclass_fields__}

    @classmethod
    def from_arrays(cls, data, where=None):
        """Inverse of :meth:`to_arrays`.

        Parameters
        ----------
        data : mapping
            Arrays keyed ``surf_<field>``.
        where : str, optional
            File name for error messages.

        Returns
        -------
        HandSurface
        """
        kw = {}
        for k in cls.__dataclass_fields__:
            key = f"surf_{k}"
            if key not in data:
                raise HandRigError(f"missing array {key!r}", where=where)
            v = np.asarray(data[key])
            kw[k] = float(v) if k in ("blend_palm", "blend_digit") else v
        return cls(**kw)

    # -- evaluation -------------------------------------------------------------------
    def primitive_distance(self, p):
        """Distance bound of ``p`` to every primitive.

        Parameters
        ----------
        p : numpy.ndarray
            Shape ``(N, 3)``.

        Returns
        -------
        numpy.ndarray
            Shape ``(N, P)``; negative inside a primitive.
        """
        p = np.asarray(p, dtype=np.float64)
        d = self.tails - self.heads  # (P, 3)
        dd = np.einsum("ij,ij->i", d, d)
        rel = p[:, None, :] - self.heads[None]  # (N, P, 3)
        t = np.clip(np.einsum("npk,pk->np", rel, d) / dd, 0.0, 1.0)
        q = rel - t[..., None] * d[None]
        # Squash along the flat axis: distance measured in a stretched space, then
        # scaled back by the thickness factor so it stays a lower bound (Lipschitz <= 1).
        along = np.einsum("npk,pk->np", q, self.flat_axis)
        q = q + (along / self.flat - along)[..., None] * self.flat_axis[None]
        r = self.r_head + t * (self.r_tail - self.r_head)
        return (np.linalg.norm(q, axis=-1) - r) * self.flat

    def sdf(self, p, chunk=65536):
        """Signed distance bound of the surface (negative inside), shape ``(N,)``.

        Parameters
        ----------
        p : numpy.ndarray
            Shape ``(N, 3)``, metres.
        chunk : int
            Points evaluated at a time (bounds memory).

        Returns
        -------
        numpy.ndarray
        """
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(p))
        for a in range(0, len(p), chunk):
            out[a:a + chunk] = self._sdf(p[a:a + chunk])
        return out

    def _sdf(self, p):
        d = self.primitive_distance(p)
        palm = _smin_many(d[:, self.group == 0], self.blend_palm * 0.6)
        best = None
        for g in range(1, len(DIGITS) + 1):
            cols = self.group == g
            if not cols.any():
                continue
            digit = _smin_many(d[:, cols], self.blend_digit)
            joined = _smin(palm, digit, self.blend_palm)
            best = joined if best is None else np.minimum(best, joined)
        f = palm if best is None else best
        cut = -((p - self.cut_point) @ self.cut_normal)
        return np.maximum(f, cut)

    def gradient(self, p, eps=1e-5):
        """Central-difference gradient of :meth:`sdf`, shape ``(N, 3)``.

        Parameters
        ----------
        p : numpy.ndarray
            Shape ``(N, 3)``.
        eps : float
            Step, metres.

        Returns
        -------
        numpy.ndarray
        """
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        return self._value_grad(p, eps)[1]

    def _value_grad(self, p, eps=1e-5):
        """Value and forward-difference gradient: four evaluations in one batch."""
        n = len(p)
        stack = np.concatenate([p, p + [eps, 0, 0], p + [0, eps, 0], p + [0, 0, eps]])
        f = self.sdf(stack)
        f0 = f[:n]
        g = np.stack([(f[(k + 1) * n:(k + 2) * n] - f0) / eps for k in range(3)], axis=1)
        return f0, g

    def project(self, p, iters=4):
        """Move points onto the zero level set (Newton steps along the gradient).

        Parameters
        ----------
        p : numpy.ndarray
            Shape ``(N, 3)``, near the surface.
        iters : int
            Newton iterations.

        Returns
        -------
        numpy.ndarray
            Shape ``(N, 3)``.
        """
        q = np.asarray(p, dtype=np.float64).reshape(-1, 3).copy()
        for _ in range(iters):
            f, g = self._value_grad(q)
            gg = np.maximum(np.einsum("ij,ij->i", g, g), 1e-12)
            q -= (f / gg)[:, None] * g
        return q

    def labels(self, p):
        """Ground-truth link label (index into ``LINK_NAMES``) of points on the surface.

        Parameters
        ----------
        p : numpy.ndarray
            Shape ``(N, 3)``.

        Returns
        -------
        numpy.ndarray
            Shape ``(N,)`` int.
        """
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(p), dtype=np.int64)
        for a in range(0, len(p), 65536):
            out[a:a + 65536] = self.label[np.argmin(self.primitive_distance(p[a:a + 65536]),
                                                    axis=1)]
        return out

    def bounds(self, margin=0.0):
        """Axis-aligned bounds ``(lo, hi)`` of the surface (conservative).

        Parameters
        ----------
        margin : float
            Added on every side, metres.

        Returns
        -------
        tuple of numpy.ndarray
        """
        r = np.maximum(self.r_head, self.r_tail)[:, None]
        lo = np.minimum(self.heads, self.tails) - r
        hi = np.maximum(self.heads, self.tails) + r
        return lo.min(axis=0) - margin, hi.max(axis=0) + margin

    def dense_samples(self, spacing=0.8e-3):
        """Points spread evenly over the surface (one per surface voxel), projected onto it.

        Parameters
        ----------
        spacing : float
            Voxel size, metres.

        Returns
        -------
        points : numpy.ndarray
            Shape ``(N, 3)``.
        normals : numpy.ndarray
            Shape ``(N, 3)`` unit outward normals.
        """
        lo, hi = self.bounds(2 * spacing)
        axes = [np.arange(lo[k], hi[k], spacing) + 0.5 * spacing for k in range(3)]
        # Coarse pass on a 4x grid, then the voxels of coarse cells near the surface.
        coarse = 4 * spacing
        caxes = [np.arange(lo[k], hi[k], coarse) + 0.5 * coarse for k in range(3)]
        cg = np.stack(np.meshgrid(*caxes, indexing="ij"), -1).reshape(-1, 3)
        near = cg[np.abs(self.sdf(cg)) < coarse]
        offs = (np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
                - 1.5) * spacing
        fine = (near[:, None, :] + offs[None]).reshape(-1, 3)
        del axes
        f = self.sdf(fine)
        cand = fine[np.abs(f) < 0.5 * spacing * np.sqrt(3)]
        pts = self.project(cand, iters=3)
        ok = np.abs(self.sdf(pts)) < 1e-6
        pts = pts[ok]
        g = self.gradient(pts)
        g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
        return pts, g


def _smin(a, b, k):
    """Polynomial smooth minimum (a lower bound of ``min(a, b)``)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def _smin_many(d, k):
    out = d[:, 0]
    for j in range(1, d.shape[1]):
        out = _smin(out, d[:, j], k)
    return out
