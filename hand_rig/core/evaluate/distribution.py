"""How far a set of postures is from captured real motion, as distributions.

The dataset sampler's postures should be distributed as a real hand's are, not only be
plausible one by one. Two distances, in degrees, between sampled postures and the frames
of real recordings (each recording weighted equally, so a long clip does not stand for
the whole data set):

* **closure**: the 1-Wasserstein distance between the distributions of the *closure
  index*, the mean of the twelve finger flexions (MCP, PIP, DIP of the index, middle,
  ring and little fingers) — how open or closed the hands are. Devices agree on it far
  better than on single joints (their angle zeros differ by 10-20 deg per joint, the
  mean over twelve joints much less);
* **per-DOF**: the mean over those twelve flexions of each one's 1-Wasserstein distance
  (the frames missing a DOF left out of its term).

:func:`posture_distance` computes both.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import wasserstein_distance

from ..errors import HandRigError
from ..skeleton import DOF_NAMES

#: The flexions the distances are measured on.
FINGER_FLEXIONS = tuple(f"{f}.{j}.flex" for f in ("index", "middle", "ring", "little")
                        for j in ("mcp", "pip", "dip"))
_COLS = np.array([DOF_NAMES.index(n) for n in FINGER_FLEXIONS])


def closure_index(angles_deg):
    """Mean of the twelve finger flexions of each posture.

    Parameters
    ----------
    angles_deg : array_like
        Shape ``(N, 25)`` degrees, NaN for a DOF not captured.

    Returns
    -------
    numpy.ndarray
        Shape ``(N,)``; NaN where a posture has none of the twelve.
    """
    x = np.asarray(angles_deg, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != len(DOF_NAMES):
        raise HandRigError(f"expected postures of shape (N, {len(DOF_NAMES)}); got "
                           f"{x.shape}", where="angles_deg")
    sub = x[:, _COLS]
    seen = np.isfinite(sub)
    count = seen.sum(axis=1)
    out = np.full(x.shape[0], np.nan)
    ok = count > 0
    out[ok] = np.where(seen, sub, 0.0)[ok].sum(axis=1) / count[ok]
    return out


def _weights(groups):
    return np.concatenate([np.full(len(g), 1.0 / len(g)) for g in groups])


def posture_distance(samples_deg, recordings_deg):
    """Closure and per-DOF 1-Wasserstein distances of samples from real recordings.

    Parameters
    ----------
    samples_deg : array_like
        Shape ``(N, 25)`` sampled postures, degrees.
    recordings_deg : sequence of array_like
        One ``(n_r, 25)`` array per recording (NaN where not captured); each recording
        weighs the same in total.

    Returns
    -------
    dict
        ``{"closure_deg": float, "per_dof_deg": float}``.

    Raises
    ------
    HandRigError
        No samples, no recording, or a recording without any of the twelve flexions.
    """
    samples = np.asarray(samples_deg, dtype=np.float64)
    recs = [np.asarray(r, dtype=np.float64) for r in recordings_deg]
    if samples.ndim != 2 or samples.shape[0] == 0:
        raise HandRigError("no sampled postures to compare", where="samples")
    if not recs:
        raise HandRigError("no recording to compare with", where="recordings")
    closures = []
    for i, r in enumerate(recs):
        c = closure_index(r)
        c = c[np.isfinite(c)]
        if c.size == 0:
            raise HandRigError(f"recording {i} has none of the finger flexions "
                               f"({', '.join(FINGER_FLEXIONS[:3])}, ...)", where="recordings")
        closures.append(c)
    closure = float(wasserstein_distance(closure_index(samples), np.concatenate(closures),
                                         None, _weights(closures)))
    terms = []
    for k in _COLS:
        cols = [r[np.isfinite(r[:, k]), k] for r in recs]
        cols = [c for c in cols if c.size]
        if cols:
            terms.append(wasserstein_distance(samples[:, k], np.concatenate(cols), None,
                                              _weights(cols)))
    return {"closure_deg": closure, "per_dof_deg": float(np.mean(terms))}
