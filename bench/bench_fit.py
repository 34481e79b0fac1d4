"""Rule fitting speed (issue 4): 25 rules over 100,000 frames, target <= 1 s.

Baseline, measured in the same run on the same data: the same total-least-squares
fits done the textbook way, one SVD of each rule's centred (n, 2) sample matrix.
"""

from __future__ import annotations

import time

import numpy as np

from hand_rig.core import DOF_NAMES, PostureModel
from hand_rig.core.capture_gen import MOTIONS, generate
from hand_rig.core.fit import fit_model, rules_from_model
from hand_rig.core.model import Constraint

N_RULES = 25


def _data(n_frames):
    parts, total, seed = [], 0, 0
    motions = list(MOTIONS)
    while total < n_frames:
        noisy, _, _ = generate(motions[seed % len(motions)], n_cycles=200, seed=seed)
        parts.append(noisy)
        total += len(noisy)
        seed += 1
    return np.concatenate(parts)[:n_frames]


def _rules():
    rules = rules_from_model(PostureModel.default())
    extra = [("index.mcp.abd", "middle.mcp.abd"), ("ring.mcp.abd", "middle.mcp.abd"),
             ("little.mcp.abd", "ring.mcp.abd"), ("thumb.mcp.flex", "thumb.tm.flex")]
    rules += [Constraint({a: 1.0, b: -1.0}) for a, b in extra]
    return rules[:N_RULES]


def _svd_baseline(x, rules):
    idx = {n: i for i, n in enumerate(DOF_NAMES)}
    out = []
    for r in rules:
        cols = [idx[d] for d in r.terms]
        s = x[:, cols]
        s = s[np.isfinite(s).all(axis=1)]
        mean = s.mean(axis=0)
        _, sv, vt = np.linalg.svd(s - mean, full_matrices=False)
        out.append((vt[-1], -vt[-1] @ mean, sv[-1] ** 2 / len(s)))
    return out


def _best(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(quick=False):
    """Time the fit of 25 rules to 100,000 frames (10,000 with ``quick``).

    Parameters
    ----------
    quick : bool
        Smaller data.

    Returns
    -------
    list of dict
    """
    n = 10_000 if quick else 100_000
    x = _data(n)
    rules = _rules()
    res = fit_model(x, rules=rules)
    assert len(res.rules) == N_RULES
    t_fit = _best(lambda: fit_model(x, rules=rules), 5)
    t_svd = _best(lambda: _svd_baseline(x, rules), 5)
    target = 1.0 * n / 100_000
    return [{"name": f"fit {N_RULES} rules, {n} frames", "value": t_fit, "unit": "s",
             "target": f"<= {target:g} s", "baseline": f"{t_svd:.3f} s (per-rule SVD)",
             "ok": t_fit <= target,
             "note": f"{sum(r.fitted for r in res.rules)} rules fitted; best of 5"}]


if __name__ == "__main__":
    for row in run():
        print(row)
