"""The QP of one SQP step of :class:`~.sqp.ContactSolver`: its contact rows and their solve.

Owns which capsule pairs enter a step (the closest, below :data:`NEAR_M`; a line
contact of nearly parallel capsules held at both ends of the overlap), their closest
points and gaps, the rows ``gap_k + grad_k . (x' - x) >= 0`` with the limits solved
exactly (:func:`.qp.active_set_batch`; per row the dual method, or least violation
where the pins force an overlap), and the second-order correction of a rejected step.
A mixin of :class:`~.sqp.ContactSolver` (it reads ``kin``, ``F``, ``lo``, ``hi``,
``scale``, ``movable`` and ``digit_pair`` set there). Invariant: rows that say the same
thing count once (the most restrictive), so the active set is never degenerate; a
step's answer is the QP's exact optimum.
"""

from __future__ import annotations

import numpy as np

from .distance import segment_closest
from .qp import active_set_batch, box_rows, dual_active_set, elastic

#: Pairs closer than this (metres) enter the QP of an SQP step.
NEAR_M = 0.012
#: At most this many capsule pairs per QP (the closest), and rows (with a line contact's
#: end rows).
MAX_ROWS = 12
MAX_ENTRIES = 16
#: Capsule pairs more parallel than this are held at both ends of their overlap too.
PARALLEL_SEGMENTS = 0.9
#: Unit rows more parallel than this are one constraint (the most restrictive is kept).
PARALLEL_COS = 1.0 - 1e-9
#: Sweeps of the batched active set before a row goes to the dual method (it settles in
#: a few; a row still cycling after this many is solved row by row, the same optimum).
QP_SWEEPS = 12


class SubProblem:
    """The linearised contact rows and the QP of one SQP step (mixin of ContactSolver)."""

    def _entry_points(self, ends, pairs, rows, kind):
        """Closest points and gaps of QP entries on posed capsule ``ends``.

        ``kind`` 0 is the pair's segment-to-segment gap; 1 and 2 are the gaps of the
        first capsule's head and tail to the second capsule's segment, 3 and 4 those of
        the second capsule's ends to the first one's (a line contact between two nearly
        parallel capsules is held at both ends of the overlap: one row would zig-zag).
        """
        kin = self.kin
        a = ends[:, kin.pair_a[pairs], :, rows].transpose(1, 0, 2)  # (3, M, 2)
        b = ends[:, kin.pair_b[pairs], :, rows].transpose(1, 0, 2)
        pa, pb = segment_closest(a[..., 0], a[..., 1], b[..., 0], b[..., 1])
        for k, (src, end_i, seg) in enumerate(((a, 0, b), (a, 1, b), (b, 0, a), (b, 1, a)),
                                              start=1):
            sel = kind == k
            if not sel.any():
                continue
            pt = src[:, sel, end_i]
            s0, s1 = seg[:, sel, 0], seg[:, sel, 1]
            d = s1 - s0
            t = np.clip(((pt - s0) * d).sum(axis=0) / (d * d).sum(axis=0), 0.0, 1.0)
            q = s0 + t * d
            if src is a:
                pa[:, sel], pb[:, sel] = pt, q
            else:
                pa[:, sel], pb[:, sel] = q, pt
        diff = pa - pb
        return pa, pb, np.sqrt((diff * diff).sum(axis=0)) - kin.reach[pairs]

    def _entries(self, st):
        """The contact rows of one SQP step: (slot, row, pair, kind) of each."""
        kin = self.kin
        k_all = kin.n_pairs
        masked = np.where(self.movable[:, None], st.gap, np.inf)
        m = min(MAX_ROWS, k_all)
        order = np.argsort(masked, axis=0, kind="stable")[:m]  # (m, r)
        near = np.take_along_axis(masked, order, axis=0) < NEAR_M
        jj, rr = np.nonzero(near)
        pairs = order[jj, rr]
        kind = np.zeros(pairs.size, dtype=np.int64)
        if pairs.size:
            a = st.ends[:, kin.pair_a[pairs], :, rr].transpose(1, 0, 2)
            b = st.ends[:, kin.pair_b[pairs], :, rr].transpose(1, 0, 2)
            da = a[..., 1] - a[..., 0]
            db = b[..., 1] - b[..., 0]
            cos = np.abs((da * db).sum(axis=0)) / np.sqrt((da * da).sum(axis=0)
                                                          * (db * db).sum(axis=0))
            par = np.flatnonzero(cos > PARALLEL_SEGMENTS)
            if par.size:
                rr = np.concatenate([rr, np.repeat(rr[par], 4)])
                pairs = np.concatenate([pairs, np.repeat(pairs[par], 4)])
                kind = np.concatenate([kind, np.tile(np.arange(1, 5), par.size)])
        return rr, pairs, kind

    def _qp(self, st, x, x0q, binv, low, up, held):
        """One SQP sub-problem for rows at ``x``.

        ``x0q`` and ``binv`` give the quadratic model (its unconstrained minimum and
        inverse Hessian per row). Returns the QP's answer, the active sets, and per
        contact row (entry) its row, pair, kind, gradient (metres per degree, free DOFs)
        and multiplier per metre of gap.
        """
        kin = self.kin
        r, f = x.shape
        rr, pairs, kind = self._entries(st)
        grad = np.zeros((0, f))
        norm = np.ones(0)
        if pairs.size:
            pa, pb, gap = self._entry_points(st.ends, pairs, rr, kind)
            keep = gap < NEAR_M
            # At most MAX_ENTRIES rows per posture, the closest first.
            order = np.lexsort((gap, rr))
            rank = np.arange(order.size) - np.searchsorted(rr[order], rr[order])
            keep[order[rank >= MAX_ENTRIES]] = False
            rr, pairs, kind, pa, pb, gap = (rr[keep], pairs[keep], kind[keep], pa[:, keep],
                                            pb[:, keep], gap[keep])
            grad = kin.gradients(st.twists(kin), pairs, rr, pa, pb, self.F)
            norm = np.sqrt(np.einsum("mf,mf->m", grad, grad))
            still = norm > 1e-12  # a pair no free DOF moves: nothing to decide
            grad, norm, gap = grad[still], norm[still], gap[still]
            rr, pairs, kind = rr[still], pairs[still], kind[still]
        # Slots: the entries of each row, in order.
        srt = np.argsort(rr, kind="stable")
        rr, pairs, kind, grad, norm = rr[srt], pairs[srt], kind[srt], grad[srt], norm[srt]
        gap = gap[srt] if pairs.size else np.zeros(0)
        counts = np.bincount(rr, minlength=r)
        m = max(1, int(counts.max()) if counts.size else 1)
        start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        jj = np.arange(rr.size) - start[rr]
        valid = np.zeros((m, r), dtype=bool)
        g = np.zeros((m, r, f))
        e = np.zeros((m, r))
        if pairs.size:
            valid[jj, rr] = True
            unit = grad / norm[:, None]
            g[jj, rr] = unit
            e[jj, rr] = np.einsum("mf,mf->m", unit, x[rr]) - gap / norm
            # Rows that say the same thing (two capsules of a digit meeting at a joint that
            # is the closest point; a line contact's end that is the pair's closest point):
            # only the most restrictive counts (a degenerate active set would stall).
            gram = np.einsum("jrf,krf->rjk", g, g)
            ev = e.T
            dup = (gram > PARALLEL_COS) & ((ev[:, None, :] > ev[:, :, None])
                                          | ((ev[:, None, :] == ev[:, :, None])
                                             & np.tri(m, k=-1, dtype=bool)[None]))
            keep = valid.T & ~(dup & valid.T[:, None, :]).any(axis=2)
            if (valid & ~keep.T).any():
                valid &= keep.T
                sel = keep.T[jj, rr]
                jj, rr, pairs, kind = jj[sel], rr[sel], pairs[sel], kind[sel]
                grad, norm = grad[sel], norm[sel]
        act0 = np.zeros((m, r), dtype=bool)
        group = np.full((m, r), -1)
        if pairs.size:
            act0[jj, rr] = held[rr, pairs, kind]
            group[jj, rr] = self.digit_pair[pairs]
        gt = np.swapaxes(g, 0, 1)  # (r, m, F)
        x_new, low, up, act, lam, settled = active_set_batch(
            binv, self.scale, x0q, self.lo, self.hi, gt, e.T, valid.T, low, up, act0.T,
            max_iter=QP_SWEEPS, group=group.T)
        elastic_rows = np.zeros(r, dtype=bool)
        for j in np.flatnonzero(~settled):
            v = valid[:, j]
            x_new[j], low[j], up[j], a, lj, ok = self._exact(binv[j], x0q[j], gt[j][v],
                                                             e[v, j])
            act[j] = False
            act[j, np.flatnonzero(v)] = a
            lam[j] = 0.0
            lam[j, np.flatnonzero(v)] = lj
            elastic_rows[j] = not ok
        held = np.zeros(held.shape, dtype=bool)
        if pairs.size:
            on = act[rr, jj]
            held[rr[on], pairs[on], kind[on]] = True
        lam_e = lam[rr, jj] / norm if pairs.size else np.zeros(0)  # per metre of gap
        return x_new, low, up, held, elastic_rows, (pairs, rr, kind, grad, lam_e)

    def _second_order(self, fail, x_qp, low, up, binv, trial, pairs, rr, kind, grad, lam_e):
        """Second-order correction of rejected steps (the Maratos effect), in place.

        A full step along the linearised gaps leaves the active pairs slightly overlapped
        (their curvature), so the merit rejects it although it is the right step. For
        each such row the least (``B``-norm) move that closes the active gaps as
        linearised at ``x`` is added to ``x_qp``; returns the rows changed.
        """
        use = (lam_e > 0.0) & fail[rr]
        if not use.any():
            return np.zeros(0, dtype=np.int64)
        rows = np.unique(rr[use])
        bound = low | up
        _, _, gap_t = self._entry_points(trial.ends, pairs[use], rr[use], kind[use])
        for j in rows:
            sel = rr[use] == j
            g = grad[use][sel]
            norm = np.sqrt(np.einsum("mf,mf->m", g, g))
            u = g / norm[:, None]
            u[:, bound[j]] = 0.0
            resid = -gap_t[sel] / norm
            bu = binv[j] @ u.T
            try:
                mu = np.linalg.solve(u @ bu, resid)
            except np.linalg.LinAlgError:
                continue
            d = bu @ mu
            d[bound[j]] = 0.0
            x_qp[j] = np.clip(x_qp[j] + d, self.lo, self.hi)
        return rows

    def _exact(self, hinv, x0, g, e):
        """One row by the dual method; least violation when the rows cannot all hold."""
        cb, vb = box_rows(self.lo, self.hi)
        c = np.vstack([cb, g])
        v = np.concatenate([vb, e])
        x, mult, ok = dual_active_set(hinv, x0, c, v)
        lam = mult[cb.shape[0]:]
        if not ok:
            x, _ = elastic(hinv, self.scale, x0, self.lo, self.hi, g, e)
            lam = np.zeros(len(e))
        low = x <= self.lo + 1e-9
        up = (x >= self.hi - 1e-9) & ~low
        act = np.abs(g @ x - e) <= 1e-9
        return x, low, up, act, lam, ok
