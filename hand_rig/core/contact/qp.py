"""Exact convex QPs with joint limits and linear contact rows, batched and row by row.

Each sub-problem of the contact solve (:mod:`.solve`) is, for the free DOFs ``x``,

    minimise ``1/2 x^T H x - q^T x``  subject to  ``lo <= x <= hi``,  ``G x >= e``

with ``H`` the pinned solver's ``H_FF`` (given by its inverse and the unconstrained answer
``x0 = H^-1 q``) and one row of ``G`` per capsule pair near contact (unit rows).

* :func:`active_set_batch` is the primal-dual active-set method of the box solver
  (Hintermueller, Ito & Kunisch 2002) with the contact rows added: fixing the active set
  ``A`` (DOFs at a bound, contact rows held as equalities) gives, with ``C = [I; G]``,
  ``mu_A = (C_A H^-1 C_A^T)^-1 (v_A - C_A x0)`` and ``x = x0 + H^-1 C_A^T mu_A``; the next
  set holds the rows whose multiplier or violation says so. Settled sets are exactly the
  KKT conditions. Rows are grouped by their number of active constraints, so each step is
  a few batched array operations. Rows that do not settle go to:
* :func:`dual_active_set`, the dual method of Goldfarb & Idnani (1983): from the
  unconstrained minimum it adds the most violated constraint and steps (dropping rows
  whose multiplier would turn negative) until every constraint holds. It terminates in a
  finite number of steps and detects infeasibility exactly.
* :func:`elastic` solves an infeasible problem (pins that hold two fingers through each
  other) in the least-violation sense: the contact rows get slacks ``s >= 0`` with cost
  ``rho * sum(s) + 1/2 eps |s|^2``; where the rows can be met this is the exact answer
  (an exact penalty), otherwise the overlap left is the least the limits allow.
"""

from __future__ import annotations

import numpy as np

from ..errors import HandRigError

_GATHER_BUDGET = 1 << 21  # floats per gathered block


def active_set_batch(hinv, scale, x0, lo, hi, G, e, valid, low, up, act, max_iter=30,
                     group=None):
    """Primal-dual active set for a batch of box + contact QPs.

    Parameters
    ----------
    hinv : numpy.ndarray
        Shape ``(F, F)``, ``H^-1`` (symmetric).
    scale : float
        Positive scale of the active-set test (mean diagonal of ``H``).
    x0 : numpy.ndarray
        Shape ``(R, F)`` unconstrained answers.
    lo, hi : numpy.ndarray
        Shape ``(F,)`` limits (``-inf`` / ``inf`` for none).
    G : numpy.ndarray
        Shape ``(R, m, F)`` contact rows (unit length where valid).
    e : numpy.ndarray
        Shape ``(R, m)`` right-hand sides of ``G x >= e``.
    valid : numpy.ndarray
        Shape ``(R, m)`` bool: rows in use.
    low, up, act : numpy.ndarray
        Starting active sets: ``(R, F)`` DOFs at their lower / upper bound, ``(R, m)``
        contact rows held.
    max_iter : int
        Sweeps before a row is given up (to :func:`dual_active_set`).
    group : numpy.ndarray, optional
        Shape ``(R, m)`` int: rows of one group (one pair of digits) enter the active set
        one per sweep, the most violated first (nearly parallel rows entering together
        make the step's system near-singular).

    Returns
    -------
    x : numpy.ndarray
        Shape ``(R, F)``.
    low, up, act : numpy.ndarray
        The final active sets.
    lam : numpy.ndarray
        Shape ``(R, m)`` contact multipliers (0 where inactive).
    settled : numpy.ndarray
        Shape ``(R,)`` bool: rows solved (the others are to be solved elsewhere).
    """
    r_n, f = x0.shape
    m = G.shape[1]
    n_c = f + m
    hg = G @ hinv  # (R, m, F)
    z_mat = np.empty((r_n, n_c, n_c))
    z_mat[:, :f, :f] = hinv
    z_mat[:, f:, :f] = hg
    z_mat[:, :f, f:] = np.swapaxes(hg, 1, 2)
    z_mat[:, f:, f:] = hg @ np.swapaxes(G, 1, 2)
    gx0 = np.einsum("rmf,rf->rm", G, x0)
    tol = 1e-12 * max(1.0, scale)
    c = scale
    low, up, act = low.copy(), up.copy(), act & valid
    x = x0.copy()
    mult = np.zeros((r_n, n_c))
    settled = np.zeros(r_n, dtype=bool)
    todo = np.arange(r_n)
    for _ in range(max_iter):
        if todo.size == 0:
            break
        active = np.concatenate([low[todo] | up[todo], act[todo]], axis=1)
        v = np.concatenate([np.where(low[todo], lo, hi), e[todo]], axis=1)
        rhs_all = v - np.concatenate([x0[todo], gx0[todo]], axis=1)
        xt = x0[todo].copy()
        mt = np.zeros((todo.size, n_c))
        counts = active.sum(axis=1)
        bad = np.zeros(todo.size, dtype=bool)
        for k in np.unique(counts):
            if k == 0:
                continue
            if k > f:  # more active rows than unknowns: dependent, the exact method decides
                bad[counts == k] = True
                continue
            sel_all = np.flatnonzero(counts == k)
            step = max(1, _GATHER_BUDGET // (int(k) * n_c))
            for s0 in range(0, sel_all.size, step):
                sel = sel_all[s0:s0 + step]
                rows = todo[sel]
                idx = np.argsort(~active[sel], axis=1, kind="stable")[:, :k]
                zr = z_mat[rows[:, None], idx]  # (r, k, n_c)
                sub = np.take_along_axis(zr, idx[:, None, :], axis=2)  # (r, k, k)
                rhs = np.take_along_axis(rhs_all[sel], idx, axis=1)
                try:
                    mu = np.linalg.solve(sub, rhs[..., None])[..., 0]
                except np.linalg.LinAlgError:
                    mu = np.zeros_like(rhs)
                    for j in range(sel.size):
                        try:
                            mu[j] = np.linalg.solve(sub[j], rhs[j])
                        except np.linalg.LinAlgError:
                            bad[sel[j]] = True
                # Dependent active rows (a contact row spanned by limits held): singular
                # in exact arithmetic, huge multipliers in floating point.
                huge = ~(np.abs(mu) < 1e9 * max(1.0, scale)).all(axis=1)
                if huge.any():
                    bad[sel[huge]] = True
                    mu[huge] = 0.0
                # x = x0 + Y_A mu with Y = H^-1 C^T: the rows idx of Z's first F columns.
                xt[sel] += np.einsum("rk,rkf->rf", mu, zr[:, :, :f])
                mrow = np.zeros((sel.size, n_c))
                np.put_along_axis(mrow, idx, mu, axis=1)
                mt[sel] = mrow
        box_act = active[:, :f]
        xt = np.where(box_act, np.where(low[todo], lo, hi), xt)
        z = mt[:, :f]
        lam = mt[:, f:]
        gx = np.einsum("rmf,rf->rm", G[todo], xt)
        new_low = z - c * (xt - lo) > tol
        new_up = (c * (xt - hi) - z > tol) & ~new_low
        score = lam - c * (gx - e[todo])
        new_act = (score > tol) & valid[todo]
        if group is not None:
            entering = new_act & ~act[todo]
            if entering.any():
                gr = group[todo]
                sc = np.where(entering, score, -np.inf)
                rival = (gr[:, :, None] == gr[:, None, :]) & (sc[:, None, :] > sc[:, :, None])
                new_act &= ~(entering & rival.any(axis=2))
        same = ((new_low == low[todo]).all(axis=1) & (new_up == up[todo]).all(axis=1)
                & (new_act == act[todo]).all(axis=1) & ~bad)
        done = todo[same]
        x[done] = xt[same]
        mult[done] = mt[same]
        settled[done] = True
        keep = ~same & ~bad
        low[todo], up[todo], act[todo] = new_low, new_up, new_act
        todo = todo[keep]
    return x, low, up, act, mult[:, f:], settled


def dual_active_set(hinv, x0, C, v, tol=1e-10, max_steps=500):
    """Goldfarb-Idnani dual active-set method for ``min 1/2 x^T H x - q^T x, C x >= v``.

    Parameters
    ----------
    hinv : numpy.ndarray
        Shape ``(n, n)``, ``H^-1``.
    x0 : numpy.ndarray
        Shape ``(n,)``, the unconstrained minimum ``H^-1 q``.
    C : numpy.ndarray
        Shape ``(m, n)`` constraint rows.
    v : numpy.ndarray
        Shape ``(m,)``.
    tol : float
        Violation accepted (in the units of ``C x``).
    max_steps : int
        Safety bound on the steps.

    Returns
    -------
    x : numpy.ndarray
        Shape ``(n,)``.
    mult : numpy.ndarray
        Shape ``(m,)`` multipliers (``>= 0``).
    feasible : bool
        False when the constraints cannot all hold (``x`` is then the last iterate).
    """
    x = np.array(x0, dtype=np.float64)
    m = C.shape[0]
    active = []
    u = np.zeros(0)
    norms = np.maximum(np.linalg.norm(C, axis=1), 1e-300)
    for _ in range(max_steps):
        s = C @ x - v
        viol = s / norms
        if active:
            viol[active] = np.inf
        p = int(np.argmin(viol)) if m else 0
        if m == 0 or viol[p] >= -tol:
            mult = np.zeros(m)
            mult[active] = u
            return x, mult, True
        up_ = 0.0
        n_p = C[p]
        while True:
            if active:
                n_a = C[active].T  # (n, q)
                hn = hinv @ n_a
                mm = n_a.T @ hn
                try:
                    r = np.linalg.solve(mm, hn.T @ n_p)
                except np.linalg.LinAlgError:
                    r = np.linalg.lstsq(mm, hn.T @ n_p, rcond=None)[0]
                zdir = hinv @ n_p - hn @ r
            else:
                r = np.zeros(0)
                zdir = hinv @ n_p
            t1, drop = np.inf, None
            for j in np.flatnonzero(r > 1e-14):
                q = u[j] / r[j]
                if q < t1:
                    t1, drop = q, j
            curv = float(zdir @ n_p)
            if curv <= 1e-8 * max(1.0, float(n_p @ hinv @ n_p)):
                if drop is None:
                    mult = np.zeros(m)
                    mult[active] = u
                    return x, mult, False
                u = u - t1 * r
                up_ += t1
                del active[drop]
                u = np.delete(u, drop)
                continue
            t2 = -(float(n_p @ x) - v[p]) / curv
            t = min(t1, t2)
            x = x + t * zdir
            u = u - t * r
            up_ += t
            if t2 <= t1:
                active.append(p)
                u = np.append(u, up_)
                break
            del active[drop]
            u = np.delete(u, drop)
    raise HandRigError("the contact QP did not terminate (numerically degenerate rows)",
                       where="avoid_contact")


def box_rows(lo, hi):
    """Finite limits as rows of ``C x >= v``: ``x_j >= lo_j`` and ``-x_j >= -hi_j``.

    Parameters
    ----------
    lo, hi : numpy.ndarray
        Shape ``(n,)``.

    Returns
    -------
    C : numpy.ndarray
    v : numpy.ndarray
    """
    n = lo.size
    eye = np.eye(n)
    keep_lo = np.isfinite(lo)
    keep_hi = np.isfinite(hi)
    return (np.vstack([eye[keep_lo], -eye[keep_hi]]),
            np.concatenate([lo[keep_lo], -hi[keep_hi]]))


def elastic(hinv, scale, x0, lo, hi, G, e, rho=1e4):
    """Least-violation answer of a box + contact QP whose rows cannot all hold.

    Parameters
    ----------
    hinv : numpy.ndarray
        Shape ``(F, F)``.
    scale : float
        Mean diagonal of ``H`` (sets the slack costs).
    x0 : numpy.ndarray
        Shape ``(F,)`` unconstrained answer.
    lo, hi : numpy.ndarray
        Shape ``(F,)``.
    G : numpy.ndarray
        Shape ``(m, F)`` unit contact rows.
    e : numpy.ndarray
        Shape ``(m,)``.
    rho : float
        Slack cost per unit (times ``scale``).

    Returns
    -------
    x : numpy.ndarray
        Shape ``(F,)``.
    slack : numpy.ndarray
        Shape ``(m,)``: how far each row is left unmet.
    """
    f, m = x0.size, G.shape[0]
    eps = scale
    h_aug = np.zeros((f + m, f + m))
    h_aug[:f, :f] = hinv
    h_aug[f:, f:] = np.eye(m) / eps
    y0 = np.concatenate([x0, np.full(m, -rho * scale / eps)])
    cb, vb = box_rows(lo, hi)
    rows = [np.hstack([G, np.eye(m)]), np.hstack([np.zeros((m, f)), np.eye(m)]),
            np.hstack([cb, np.zeros((cb.shape[0], m))])]
    c_aug = np.vstack(rows)
    v_aug = np.concatenate([e, np.zeros(m), vb])
    y, _, ok = dual_active_set(h_aug, y0, c_aug, v_aug)
    if not ok:  # only the limits could conflict, and they never do (lo <= hi)
        raise HandRigError("joint limits are inconsistent", where="limits")
    return y[:f], np.maximum(y[f:], 0.0)
