"""The posture Gaussian estimated from recordings, with shrinkage chosen by cross-validation.

Without limits the model's equilibrium with pins is the conditional mean of a Gaussian
(:mod:`hand_rig.core.model`), so fitting the model is estimating the mean ``mu`` and
covariance ``Sigma`` of natural postures over the captured DOFs. What is estimated,
and why (docs/fitting.md has the reasoning and the validation):

* **Recordings, not frames, are the samples of behaviour.** Frames at 100 Hz are not
  independent, and one recording is one task. Postures vary within a recording
  (``Sigma_w``, pooled) and between recordings (``Sigma_b``, the scatter of the
  recordings' means). A new recording's frame has covariance ``Sigma_w + Sigma_b``.
  Each recording weighs ``n / (n + d)`` (``n`` frames, ``d`` DOFs): long recordings
  count about equally, very short ones less.
* **The between-recording covariance is shrunk** towards ``c Sigma_w`` (the same
  synergies, scaled to the observed spread ``c``) as an inverse-Wishart posterior mean
  with ``nu d`` pseudo-recordings: ``Sigma_b* = ((R-1) Sigma_b + nu d c Sigma_w) /
  (R-1+nu d)``. With a handful of recordings ``Sigma_b`` is a rank-``R-1`` guess; with
  many it is trusted. ``nu`` is fixed at :data:`NU` (half a pseudo-recording per DOF):
  searching it as well made the leave-one-recording-out choice noisier and the
  held-out error worse on every data set we checked (docs/fitting.md).
* **The covariance is shrunk towards the anatomical prior**, the base model's own
  covariance ``T = H_base^-1`` on these DOFs (the literature's couplings: DIP follows
  PIP, adjacent MCPs move together, the thumb is nearly independent), scaled to the
  same total variance: ``(1 - lam) Sigma + lam T``.
* **Missing values** (a device without some column, dropped cells) are handled by EM:
  the expected values and conditional covariances of the missing cells given the
  observed ones.
* **Calibration offsets between devices**: with device labels, each device's mean
  offset from the mean of the device means is removed from its recordings before the
  between-recording scatter is formed (reported).
* ``lam`` is chosen by **leave-one-recording-out cross-validation** of what the
  model is used for: the completion error of held-out recordings' free DOFs given
  pinned ones, over a fixed family of pin sets (every single DOF and seeded random
  sets of 1-6 DOFs). The error of a pin set needs only the held-out recording's
  moments, so the search costs no per-frame work. One recording is split into three
  blocks for the search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import HandRigError

#: Shrinkage towards the anatomical prior tried by the cross-validation. It starts above
#: 0: a device that copies one column into another (Leap's DIP = PIP, fitted as recorded)
#: makes the sample covariance singular, and an unshrunk fit would then answer a pin of
#: the copy that disagrees with its source with couplings estimated from the device's
#: rounding noise (``lam = 0`` never won a fold on the data sets of docs/fitting.md).
LAMBDA_GRID = (0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.7)
#: Pseudo-recordings of the between-recording prior, as multiples of the DOF count
#: (``inf``: between-recording covariance proportional to the within one).
NU = 0.5
#: Random pin sets of the cross-validation (besides every single DOF).
CV_PIN_SETS = 48
#: Largest random pin set of the cross-validation.
CV_MAX_PINS = 6
#: EM iterations for missing values (and the convergence tolerance, degrees).
EM_ITER = 100
EM_TOL_DEG = 1e-5
#: Blocks a single recording is split into for the cross-validation.
BLOCKS = 3


@dataclass
class Moments:
    """First and second moments of one recording over the captured DOFs.

    Attributes
    ----------
    name : str
    mean : numpy.ndarray
        Shape ``(d,)`` degrees.
    scatter : numpy.ndarray
        Shape ``(d, d)``: mean of ``(x - mean)(x - mean)^T`` (with missing cells'
        conditional covariance), degrees squared.
    n : int
        Frames.
    device : str
    """

    name: str
    mean: np.ndarray
    scatter: np.ndarray
    n: int
    device: str = ""

    @property
    def weight(self):
        """Weight of the recording before normalisation, ``n / (n + d)``."""
        return self.n / (self.n + self.mean.size)


@dataclass
class GaussianFit:
    """The estimated posture Gaussian over the captured DOFs.

    Attributes
    ----------
    mean : numpy.ndarray
        Shape ``(d,)``.
    cov : numpy.ndarray
        Shape ``(d, d)``.
    lam, nu : float
        The chosen shrinkage towards the prior and the between-recording prior
        strength (pseudo-recordings per DOF).
    cv : list of dict
        The cross-validation table: ``{"lam", "nu", "rms_deg"}`` per candidate.
    offsets : dict
        Device -> removed calibration offset per DOF (degrees), with several devices.
    recordings : int
    """

    mean: np.ndarray
    cov: np.ndarray
    lam: float
    nu: float
    cv: list = field(default_factory=list)
    offsets: dict = field(default_factory=dict)
    recordings: int = 0


# -- moments with missing values ------------------------------------------------------
def recording_moments(recordings, cols):
    """Per-recording means and scatters over ``cols``, missing values by EM.

    The recordings share one within-recording covariance for the imputation; a DOF a
    recording never has gets the value its observed DOFs predict from the other
    recordings' mean.

    Parameters
    ----------
    recordings : sequence of hand_rig.core.fit.clean.Recording
        Cleaned recordings.
    cols : numpy.ndarray
        Indices of the captured DOFs (``d`` of them).

    Returns
    -------
    list of Moments
    """
    xs = [np.asarray(r.angles_deg, dtype=np.float64)[:, cols] for r in recordings]
    d = len(cols)
    obs = [np.isfinite(x) for x in xs]
    if all(o.all() for o in obs):
        out = []
        for r, x in zip(recordings, xs):
            m = x.mean(axis=0)
            dx = x - m
            out.append(Moments(r.name, m, dx.T @ dx / x.shape[0], x.shape[0], r.device))
        return out
    return _em_moments(recordings, xs, obs, d)


def _em_moments(recordings, xs, obs, d):
    """EM for per-recording means and a shared within covariance, with missing cells.

    Complete rows enter through sums computed once. Each iteration imputes every
    incomplete row at once by the precision form of the conditional mean,
    ``x_M = mu_M - P_MM^-1 P_M: (x - mu)`` with the missing deviations at 0, batched over
    rows with the same number of missing cells (``P_MM`` is small), and adds the
    conditional covariance ``P_MM^-1`` of the missing cells to the scatter.
    """
    r_count = len(xs)
    n = np.array([x.shape[0] for x in xs])
    allx = np.concatenate(xs)
    allo = np.concatenate(obs)
    rec = np.repeat(np.arange(r_count), n)
    seen = allo.sum(axis=0)
    grand = np.where(allo, allx, 0.0).sum(axis=0) / np.maximum(seen, 1)
    means = np.empty((r_count, d))
    for ri, (x, o) in enumerate(zip(xs, obs)):
        cnt = o.sum(axis=0)
        means[ri] = np.where(cnt > 0, np.where(o, x, 0.0).sum(axis=0) / np.maximum(cnt, 1),
                             grand)
    dev0 = np.where(allo, allx - means[rec], 0.0)
    sigma = np.diag(np.maximum((dev0 * dev0).sum(axis=0) / np.maximum(seen, 1), 1e-6))
    complete = allo.all(axis=1)
    sum_c = np.zeros((r_count, d))
    sq_c = np.zeros((r_count, d, d))
    for ri in range(r_count):
        rows = allx[complete & (rec == ri)]
        sum_c[ri] = rows.sum(axis=0)
        sq_c[ri] = rows.T @ rows
    inc = np.flatnonzero(~complete)
    xi = np.where(allo[inc], allx[inc], 0.0)
    oi = allo[inc]
    ri_ = rec[inc]
    k_miss = (~oi).sum(axis=1)
    groups = []
    for k in np.unique(k_miss):
        rows = np.flatnonzero(k_miss == k)
        miss = np.nonzero(~oi[rows])[1].reshape(rows.size, int(k))
        groups.append((rows, miss))
    whole = [~o.any(axis=0) for o in obs]  # DOFs a recording never has
    w = n / (n + d)
    w = w / w.sum()
    scat = np.zeros((r_count, d, d))
    rec_rows = [np.flatnonzero(ri_ == ri) for ri in range(r_count)]
    for _ in range(EM_ITER):
        prec = np.linalg.inv(sigma)
        filled = np.where(oi, xi, means[ri_])
        cond = np.zeros((r_count, d, d))
        dev = filled - means[ri_]
        for rows, miss in groups:
            pm = prec[miss]  # (r, k, d): the missing rows of P
            pmm = np.take_along_axis(pm, miss[:, None, :], axis=2)  # (r, k, k)
            inv_mm = np.linalg.inv(pmm)
            rhs = np.einsum("rkd,rd->rk", pm, dev[rows])
            x_m = np.take_along_axis(filled[rows], miss, axis=1) - \
                np.einsum("rkj,rj->rk", inv_mm, rhs)
            sub = filled[rows]
            np.put_along_axis(sub, miss, x_m, axis=1)
            filled[rows] = sub
            kk = miss.shape[1]
            ii = np.repeat(miss, kk, axis=1)
            jj = np.tile(miss, (1, kk))
            np.add.at(cond, (ri_[rows][:, None], ii, jj), inv_mm.reshape(rows.size, -1))
        new_means = np.empty_like(means)
        for ri in range(r_count):
            f = filled[rec_rows[ri]]
            new_means[ri] = (sum_c[ri] + f.sum(axis=0)) / n[ri]
            second = (sq_c[ri] + f.T @ f + cond[ri]) / n[ri]
            scat[ri] = second - np.outer(new_means[ri], new_means[ri])
        pooled_mean = w @ new_means
        new_sigma = np.einsum("r,rij->ij", w, scat)
        new_sigma = 0.5 * (new_sigma + new_sigma.T) + 1e-9 * np.eye(d)
        for ri in range(r_count):
            miss = whole[ri]
            if miss.any() and (~miss).any():
                o = ~miss
                b = np.linalg.solve(new_sigma[np.ix_(o, o)], new_sigma[np.ix_(miss, o)].T).T
                new_means[ri][miss] = pooled_mean[miss] + b @ (new_means[ri][o] - pooled_mean[o])
        step = max(float(np.max(np.abs(new_means - means))),
                   float(np.max(np.abs(new_sigma - sigma))))
        means, sigma = new_means, new_sigma
        if step < EM_TOL_DEG:
            break
    return [Moments(r.name, m, 0.5 * (sc + sc.T), x.shape[0], r.device)
            for r, x, m, sc in zip(recordings, xs, means, scat)]


def split_blocks(moment_source, cols, n_blocks=BLOCKS):
    """One recording as ``n_blocks`` contiguous pseudo-recordings (for the CV only).

    Parameters
    ----------
    moment_source : hand_rig.core.fit.clean.Recording
        The recording.
    cols : numpy.ndarray
        Captured DOF indices.
    n_blocks : int
        Number of blocks.

    Returns
    -------
    list of Moments
    """
    from .clean import Recording

    x = moment_source.angles_deg
    edges = np.linspace(0, x.shape[0], n_blocks + 1).astype(int)
    parts = [Recording(f"{moment_source.name}[block {i}]", x[a:b], moment_source.device)
             for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])) if b > a]
    return recording_moments(parts, cols)


# -- pooling and shrinkage -------------------------------------------------------------
def device_offsets(moments):
    """Mean offset of each device from the mean of the device means.

    Parameters
    ----------
    moments : sequence of Moments

    Returns
    -------
    dict
        Device -> offset ``(d,)`` (empty with one device).
    """
    devices = sorted({m.device for m in moments})
    if len(devices) < 2:
        return {}
    dm = {}
    for dv in devices:
        ms = [m for m in moments if m.device == dv]
        w = np.array([m.weight for m in ms])
        dm[dv] = sum(wi * m.mean for wi, m in zip(w / w.sum(), ms))
    grand = np.mean(list(dm.values()), axis=0)
    return {dv: dm[dv] - grand for dv in devices}


def pooled(moments, prior, lam, nu, offsets=None):
    """The shrunk Gaussian of some recordings.

    Parameters
    ----------
    moments : sequence of Moments
        The training recordings.
    prior : numpy.ndarray
        Shape ``(d, d)``, the prior covariance (scaled here to the data's variance).
    lam : float
        Shrinkage towards the prior, in ``[0, 1]``.
    nu : float
        Between-recording prior strength, pseudo-recordings per DOF (``inf`` allowed).
    offsets : dict, optional
        Device calibration offsets to remove (:func:`device_offsets`).

    Returns
    -------
    mean : numpy.ndarray
    cov : numpy.ndarray
    """
    parts = _Fold(moments, moments[0], offsets or {})
    return _combine(parts.mu, parts.sw, parts.sb, parts.r, prior, lam, nu)


def cv_pin_masks(d, seed=0, n_sets=CV_PIN_SETS, max_pins=CV_MAX_PINS):
    """The fixed family of pin sets the cross-validation scores.

    Parameters
    ----------
    d : int
        Captured DOFs.
    seed : int
        Seed of the random sets.
    n_sets, max_pins : int
        Random sets of ``1..max_pins`` DOFs (capped at ``d - 1``).

    Returns
    -------
    numpy.ndarray
        Shape ``(S, d)`` bool, True = pinned; every single DOF first.
    """
    masks = [np.eye(d, dtype=bool)[i] for i in range(d)] if d > 1 else []
    rng = np.random.default_rng(seed)
    top = min(max_pins, d - 1)
    for _ in range(n_sets if top >= 1 else 0):
        k = int(rng.integers(1, top + 1))
        m = np.zeros(d, dtype=bool)
        m[rng.choice(d, size=k, replace=False)] = True
        masks.append(m)
    return np.array(masks, dtype=bool).reshape(-1, d)


def mask_groups(masks):
    """Pin sets grouped by size: ``[(k, pinned indices (S_k, k)), ...]``.

    Parameters
    ----------
    masks : numpy.ndarray
        Shape ``(S, d)`` bool.

    Returns
    -------
    list of (int, numpy.ndarray)
    """
    sizes = masks.sum(axis=1)
    out = []
    for k in np.unique(sizes):
        rows = masks[sizes == k]
        out.append((int(k), np.nonzero(rows)[1].reshape(rows.shape[0], int(k))))
    return out


def completion_sse(mean, cov, test, masks, groups=None):
    """Sum of squared completion errors of a held-out recording, per free-DOF cell.

    For pin set ``P`` the conditional mean predicts ``x ~ mean + B (x_P - mean_P)`` with
    ``B = cov[:, P] cov_PP^-1`` (exact on ``P``), so the expected squared error over
    the test frames needs only the test moments ``M = scatter + (m - mean)(m - mean)^T``:
    ``tr(M) - 2 tr(B M[P, :]) + tr(B M_PP B^T)``.

    Parameters
    ----------
    mean, cov : numpy.ndarray
        The model's Gaussian, ``(d,)`` and ``(d, d)``.
    test : Moments
        The held-out recording.
    masks : numpy.ndarray
        Shape ``(S, d)`` bool pin sets.
    groups : list, optional
        ``mask_groups(masks)``, when the caller holds it.

    Returns
    -------
    sse : float
        Squared error summed over pin sets and free DOFs, per frame.
    cells : int
        Free-DOF cells per frame over the pin sets.
    """
    if masks.shape[0] == 0:
        return 0.0, 0
    groups = mask_groups(masks) if groups is None else groups
    dm = test.mean - mean
    m = test.scatter + np.outer(dm, dm)
    sse = completion_sse_batch(cov[None], m[None], groups)[0]
    return float(sse), int((~masks).sum())


def completion_sse_batch(covs, seconds, groups):
    """:func:`completion_sse` for a stack of models and test moments at once.

    Parameters
    ----------
    covs : numpy.ndarray
        Shape ``(C, d, d)`` model covariances.
    seconds : numpy.ndarray
        Shape ``(C, d, d)`` test second moments about each model's mean.
    groups : list
        :func:`mask_groups` of the pin sets.

    Returns
    -------
    numpy.ndarray
        Shape ``(C,)`` squared errors summed over pin sets and free DOFs, per frame.
    """
    sse = np.zeros(covs.shape[0])
    tr = np.trace(seconds, axis1=1, axis2=2)
    for _, p in groups:
        pp = (slice(None), p[:, :, None], p[:, None, :])
        bt = np.linalg.solve(covs[pp], covs[:, p])  # (C, S, k, d): B^T per pin set
        sse += p.shape[0] * tr - 2.0 * np.einsum("cskd,cskd->c", bt, seconds[:, p]) \
            + np.einsum("cskd,cskd->c", seconds[pp] @ bt, bt)
    return sse


class _Fold:
    """One cross-validation fold: the training parts that do not depend on (lam, nu)."""

    def __init__(self, train, test, offsets):
        w = np.array([m.weight for m in train])
        w = w / w.sum()
        means = [m.mean - offsets.get(m.device, 0.0) for m in train]
        self.mu = sum(wi * m for wi, m in zip(w, means))
        self.sw = sum(wi * m.scatter for wi, m in zip(w, train))
        self.r = len(train)
        self.sb = ((self.r / (self.r - 1)) * sum(wi * np.outer(m - self.mu, m - self.mu)
                                                 for wi, m in zip(w, means))
                   if self.r > 1 else None)
        self.test = test if not offsets else Moments(
            test.name, test.mean - offsets.get(test.device, 0.0), test.scatter, test.n,
            test.device)


def _combine(mu, sw, sb, r, prior, lam, nu):
    """``(1 - lam) (Sigma_w + Sigma_b*) + lam T`` (module docstring)."""
    d = prior.shape[0]
    cov = sw
    if sb is not None:
        c = float(np.trace(sb) / max(np.trace(sw), 1e-12))
        if math.isinf(nu):
            sb_star = c * sw
        else:
            k = nu * d
            sb_star = ((r - 1) * sb + k * c * sw) / (r - 1 + k)
        cov = sw + sb_star
    t = prior * (np.trace(cov) / np.trace(prior))
    cov = (1.0 - lam) * cov + lam * t
    return mu, 0.5 * (cov + cov.T)


def select(moments, prior, masks, offsets=None, lam_grid=LAMBDA_GRID, nu_grid=(NU,)):
    """Choose ``(lam, nu)`` by leave-one-recording-out completion error.

    Parameters
    ----------
    moments : sequence of Moments
        At least two recordings (split one into blocks first).
    prior : numpy.ndarray
        Prior covariance ``(d, d)``.
    masks : numpy.ndarray
        Pin sets (:func:`cv_pin_masks`).
    offsets : dict, optional
        Device offsets.
    lam_grid, nu_grid : sequence of float
        Candidates (``nu`` is :data:`NU` unless a caller searches it too).

    Returns
    -------
    lam, nu : float
    table : list of dict
        ``{"lam", "nu", "rms_deg"}`` per candidate, pooled over folds.
    """
    if len(moments) < 2:
        raise HandRigError("cross-validation needs at least two recordings or blocks",
                           where="captures")
    offsets = offsets or {}
    folds = [_Fold([m for j, m in enumerate(moments) if j != t], test, offsets)
             for t, test in enumerate(moments)]
    groups = mask_groups(masks)
    weights = np.array([f.test.weight for f in folds])
    cells = float((~masks).sum()) * weights.sum()
    seconds = []
    for f in folds:
        dm = f.test.mean - f.mu
        seconds.append(f.test.scatter + np.outer(dm, dm))
    seconds = np.array(seconds)
    table = []
    best = None
    for nu in nu_grid:
        covs = np.array([[_combine(f.mu, f.sw, f.sb, f.r, prior, lam, nu)[1] for f in folds]
                         for lam in lam_grid])  # (L, F, d, d)
        n_l, n_f = covs.shape[:2]
        sse = completion_sse_batch(covs.reshape((n_l * n_f,) + covs.shape[2:]),
                                   np.tile(seconds, (n_l, 1, 1)), groups).reshape(n_l, n_f)
        for lam, row in zip(lam_grid, sse):
            rms = math.sqrt(max(float(row @ weights), 0.0) / cells) if cells else math.nan
            table.append({"lam": lam, "nu": nu, "rms_deg": rms})
            if best is None or rms < best[0] - 1e-12:
                best = (rms, lam, nu)
    return best[1], best[2], table


def fit_gaussian(recordings, cols, prior, seed=0, use_devices=True):
    """Estimate the posture Gaussian over ``cols`` (module docstring).

    Parameters
    ----------
    recordings : sequence of hand_rig.core.fit.clean.Recording
        Cleaned recordings.
    cols : numpy.ndarray
        Indices of the captured DOFs.
    prior : numpy.ndarray
        Shape ``(d, d)`` prior covariance (the base model's, on ``cols``).
    seed : int
        Seed of the cross-validation's random pin sets.
    use_devices : bool
        Remove device calibration offsets when recordings have several devices.

    Returns
    -------
    GaussianFit
    """
    moments = recording_moments(recordings, cols)
    offsets = device_offsets(moments) if use_devices else {}
    d = len(cols)
    masks = cv_pin_masks(d, seed)
    if len(moments) >= 2:
        cv_moments = moments
    else:
        cv_moments = split_blocks(recordings[0], cols)
    if len(cv_moments) >= 2 and masks.shape[0]:
        lam, nu, table = select(cv_moments, prior, masks, offsets)
    else:
        lam, nu, table = LAMBDA_GRID[len(LAMBDA_GRID) // 2], NU, []
    mu, cov = pooled(moments, prior, lam, nu, offsets)
    return GaussianFit(mu, cov, lam, nu, table, {k: v.tolist() for k, v in offsets.items()},
                       len(moments))
