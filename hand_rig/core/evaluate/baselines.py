"""The baselines a posture model is compared with, fitted on the training frames.

* ``rest``: every free DOF at 0 (the rig's flat rest posture);
* ``mean``: the mean posture of the training frames;
* ``linear``: a least-squares linear regression from the pinned DOFs (and a constant)
  to each free DOF, fitted for that pin set on the training frames: the best linear
  predictor for data like the training data, and a separate model per pin set;
* ``pca``: the prior parametric hand models use (MANO and its kin): the training
  postures' mean plus ``k`` principal components, completed from the pinned DOFs by
  least squares over the component coefficients with their Gaussian prior — the
  posterior mean of probabilistic PCA (Tipping & Bishop 1999: covariance
  ``W W^T + sigma^2 I``, ``sigma^2`` the mean of the discarded eigenvalues), with the
  training moments estimated by EM where rows have gaps.
"""

from __future__ import annotations

import numpy as np

from ..skeleton import DOF_NAMES

_N = len(DOF_NAMES)
_IDX = {n: i for i, n in enumerate(DOF_NAMES)}
#: Baselines, in table order.
BASELINES = ("linear", "pca", "mean", "rest")
#: Principal components of the PCA prior (MANO's default is 6).
PCA_K = 6


def _moments_with_gaps(x):
    """Maximum-likelihood mean and covariance of rows with gaps (EM).

    A device without some column in some recordings (or a derived column left out)
    leaves few complete rows; the PCA prior is fitted on every observed cell instead,
    by the same EM for a Gaussian with missing values as the fit
    (:func:`hand_rig.core.fit.gaussian.recording_moments`, the rows as one recording).

    Parameters
    ----------
    x : numpy.ndarray
        Shape ``(N, d)``, NaN for missing.

    Returns
    -------
    tuple of numpy.ndarray or None
        ``(mean (d,), cov (d, d))``; None with fewer than two observations of a column.
    """
    from ..fit.clean import Recording
    from ..fit.gaussian import recording_moments

    seen = np.isfinite(x)
    if x.shape[1] == 0 or (seen.sum(axis=0) < 2).any():
        return None
    m = recording_moments([Recording("training", x)], np.arange(x.shape[1]))[0]
    return m.mean, m.scatter


class Baselines:
    """The baselines of one training set.

    Parameters
    ----------
    train : numpy.ndarray
        Shape ``(N, 25)`` degrees, NaN allowed.
    pca_k : int
        Components of the PCA prior.
    """

    def __init__(self, train, pca_k=PCA_K):
        train = np.asarray(train, dtype=np.float64)
        self.train = train
        self.cols = np.flatnonzero(np.isfinite(train).any(axis=0))
        mean = np.zeros(_N)
        mean[self.cols] = np.nanmean(train[:, self.cols], axis=0)
        self.mean = mean
        full = train[:, self.cols]
        complete = np.isfinite(full).all(axis=1)
        full = full[complete]
        # Every training row complete: per-pin-set regressions come from the moments
        # (ordinary least squares with a constant is exactly this), not one lstsq each.
        self._moments = None
        if complete.all() and full.shape[0] > 1:
            m = full.mean(axis=0)
            dx = full - m
            self._moments = (m, dx.T @ dx / full.shape[0], full.shape[0])
        self._pca_cov = None
        # Complete rows: the regression's moments are already the PCA prior's.
        moments = (self._moments[:2] if self._moments is not None
                   else _moments_with_gaps(train[:, self.cols]))
        if moments is not None:
            self._pca_mean, cov = moments
            evals, evecs = np.linalg.eigh(cov)
            evals, evecs = np.maximum(evals[::-1], 0.0), evecs[:, ::-1]
            k = int(min(max(pca_k, 1), len(self.cols)))
            sigma2 = float(np.mean(evals[k:])) if k < len(evals) else 0.0
            sigma2 = max(sigma2, 1e-6 * float(evals[0]) + 1e-12)
            w = evecs[:, :k] * np.sqrt(np.maximum(evals[:k] - sigma2, 0.0))
            self._pca_cov = w @ w.T + sigma2 * np.eye(len(self.cols))
        self.pca_k = pca_k

    def predict(self, method, test, pinned):
        """Predicted angles of the test frames, shape ``(N, 25)``.

        Parameters
        ----------
        method : {"rest", "mean", "linear", "pca"}
            Baseline.
        test : numpy.ndarray
            Shape ``(N, 25)``; pinned columns finite.
        pinned : sequence of str
            The pinned DOFs.

        Returns
        -------
        numpy.ndarray
            Pinned columns hold the given angles.
        """
        n = test.shape[0]
        p = np.array([_IDX[x] for x in pinned], dtype=np.int64)
        if method == "rest":
            out = np.zeros((n, _N))
        elif method == "mean":
            out = np.tile(self.mean, (n, 1))
        elif method == "linear":
            out = self._linear(test, p)
        elif method == "pca":
            out = self._pca(test, p)
        else:
            raise ValueError(method)
        out[:, p] = test[:, p]
        return out

    def _linear(self, test, p):
        if self._moments is not None and set(p.tolist()) <= set(self.cols.tolist()):
            m, c, n = self._moments
            pos = {k: i for i, k in enumerate(self.cols)}
            pi = [pos[k] for k in p]
            fi = [i for i in range(len(self.cols)) if i not in set(pi)]
            out = np.tile(self.mean, (test.shape[0], 1))
            if n > p.size + 1:
                b = np.linalg.lstsq(c[np.ix_(pi, pi)], c[np.ix_(pi, fi)], rcond=None)[0]
                out[:, self.cols[fi]] = m[fi] + (test[:, p] - m[pi]) @ b
            return out
        train = self.train
        coef = np.zeros((p.size + 1, _N))
        coef[-1] = self.mean
        rows = np.isfinite(train[:, p]).all(axis=1)
        design = np.column_stack([train[rows][:, p], np.ones(int(rows.sum()))])
        free = [k for k in self.cols if k not in set(p.tolist())]
        ys = train[rows][:, free]
        ok_all = np.isfinite(ys).all(axis=0)
        if ok_all.any() and design.shape[0] > p.size + 1:
            cols = np.array(free)[ok_all]
            coef[:, cols] = np.linalg.lstsq(design, ys[:, ok_all], rcond=None)[0]
        for j in np.flatnonzero(~ok_all):  # columns with gaps: one fit each
            k = free[j]
            ok = np.isfinite(ys[:, j])
            if ok.sum() > p.size + 1:
                coef[:, k] = np.linalg.lstsq(design[ok], ys[ok, j], rcond=None)[0]
        return np.column_stack([test[:, p], np.ones(test.shape[0])]) @ coef

    def _pca(self, test, p):
        out = np.tile(self.mean, (test.shape[0], 1))
        if self._pca_cov is None:
            return out
        pos = {k: i for i, k in enumerate(self.cols)}
        pin = [pos[k] for k in p if k in pos]
        if not pin:
            out[:, self.cols] = self._pca_mean
            return out
        free = [i for i in range(len(self.cols)) if i not in set(pin)]
        c = self._pca_cov
        b = np.linalg.solve(c[np.ix_(pin, pin)], c[np.ix_(pin, free)])
        pinned_cols = self.cols[pin]
        pred = self._pca_mean[free] + (test[:, pinned_cols] - self._pca_mean[pin]) @ b
        out[:, self.cols[free]] = pred
        return out
