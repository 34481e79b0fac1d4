"""Fitting the posture model to captured motion (paper §3.4).

:func:`fit_model` is the one entry. Its methods:

* ``"gaussian"`` (default): the model's energy is the negative log-density of a
  Gaussian over postures, so the fit estimates that Gaussian's mean (the springs'
  rest posture) and covariance (stiffness and couplings) from the recordings, with
  shrinkage chosen by leave-one-recording-out cross-validation
  (:mod:`.gaussian`), after cleaning (:mod:`.clean`), and writes it exactly as
  springs and rules (:mod:`.encode`). One model answers every pin set.
* ``"sparse"``: the same Gaussian projected on a tree of pair couplings — the Chow-Liu
  tree of the data (default) or the base model's anatomical pairs — written as
  readable pair rules (:mod:`.sparse`).
* ``"paper"``: the paper's method, a total-least-squares line per rule pair with
  Eq. 16-style weights (:mod:`.pairs`); the springs stay at rest 0.

DOFs a capture lacks keep the base model's springs, limits and rules
(:meth:`PostureModel.anatomical` by default).
"""

from __future__ import annotations

import hashlib
import logging
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ..errors import HandRigError
from ..model import PostureModel
from ..skeleton import DOF_NAMES
from .pairs import (
    FLOOR_DEG,
    MIN_RANGE_DEG,
    MIN_SAMPLES,
    TOLERANCE_DEG,
    WEIGHTINGS,
    FitResult,
    RuleFit,
    fit_line,
    fit_pairs,
    fit_rules,
    propose_pairs,
    read_rule_set,
    rules_from_model,
    rules_from_pairs,
)

__all__ = ["FLOOR_DEG", "METHODS", "MIN_RANGE_DEG", "MIN_SAMPLES", "TOLERANCE_DEG",
           "WEIGHTINGS", "FitResult", "RuleFit", "fit_line", "fit_model", "fit_pairs",
           "fit_rules", "propose_pairs", "read_rule_set", "rules_from_model",
           "rules_from_pairs"]

log = logging.getLogger(__name__)

#: Fit methods, the default first.
METHODS = ("gaussian", "sparse", "paper")
#: Pair sources of the sparse method, the default first.
PAIR_SOURCES = ("chow-liu", "anatomical")


def _version():
    from .._version import __version__

    return __version__


def _sha256(name):
    p = Path(name)
    if not p.is_file():
        return None
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _provenance(captures, method, options, kept):
    data = []
    for c, n in zip(captures, kept):
        entry = {"name": str(c.name), "frames": int(n)}
        sha = _sha256(c.name)
        if sha:
            entry["sha256"] = sha
        data.append(entry)
    return {"data": data, "method": method, "options": options,
            "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "hand_rig_version": _version()}


def _as_captures(captures):
    from ..capture import Capture

    if isinstance(captures, np.ndarray):
        return [Capture("angles", captures)]
    captures = list(captures)
    if not captures:
        raise HandRigError("no capture given", where="captures")
    return captures


def fit_model(captures, method="gaussian", base=None, rules=None, weighting="precision",
              tolerance_deg=TOLERANCE_DEG, floor_deg=FLOOR_DEG, pairs="chow-liu",
              min_abs_r=0.0, devices=None, seed=0, derived="keep", report=None):
    """Fit a posture model to captured motion.

    Parameters
    ----------
    captures : sequence of Capture or array_like
        The recordings (one :class:`~hand_rig.core.capture.Capture` each), or one
        ``(N, 25)`` array of angles in degrees.
    method : {"gaussian", "sparse", "paper"}
        See the module docstring.
    base : PostureModel, optional
        Limits, the springs and rules of DOFs not captured, and the prior of the
        shrinkage; default :meth:`PostureModel.anatomical`.
    rules : sequence of Constraint, optional
        ``"paper"`` only: the rule set (default: the rules of ``base``).
    weighting : {"precision", "paper", "uniform"}
        ``"paper"`` only: weight scheme (:mod:`.pairs`).
    tolerance_deg, floor_deg : float
        ``"paper"`` only: parameters of the precision weighting.
    pairs : {"chow-liu", "anatomical"}
        ``"sparse"`` only: the Chow-Liu tree of the data or the base model's pairs.
    min_abs_r : float
        ``"sparse"`` with ``pairs="chow-liu"``: weakest coupling kept.
    devices : sequence of str, optional
        A calibration group per capture (offsets between groups are removed).
    seed : int
        Seed of the cross-validation's random pin sets.
    derived : {"keep", "drop"}
        Not ``"paper"``: a column a device derived from another (Leap's DIP = PIP) is
        fitted as recorded (``"keep"``: a model of that device's output) or left out
        (``"drop"``: the base model's coupling instead; for a model meant for other
        devices, as the shipped default). Reported either way (:mod:`.clean`).
    report : callable, optional
        ``report(message)`` for progress lines.

    Returns
    -------
    FitResult
        ``result.model`` round-trips through :meth:`PostureModel.from_dict`.
    """
    if method not in METHODS:
        raise HandRigError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}",
                           where="method")
    t0 = time.perf_counter()
    base = base or PostureModel.anatomical()
    caps = _as_captures(captures)
    if method == "paper":
        res = fit_pairs(caps, rules=rules, base=base, weighting=weighting,
                        tolerance_deg=tolerance_deg, floor_deg=floor_deg, report=report)
        prov = _provenance(caps, "paper", {"weighting": weighting,
                                           "tolerance_deg": float(tolerance_deg),
                                           "floor_deg": float(floor_deg)},
                           [c.n_frames for c in caps])
        res.model = res.model.replace(provenance=prov)
        return res
    if rules is not None:
        raise HandRigError(f"a rule set applies to method 'paper' only (method {method!r} "
                           "fits every coupling)", where="rules")
    if pairs not in PAIR_SOURCES:
        raise HandRigError(f"unknown pair source {pairs!r}; expected one of "
                           f"{', '.join(PAIR_SOURCES)}", where="pairs")
    from .clean import clean_captures
    from .encode import encode
    from .gaussian import fit_gaussian

    cleaned = clean_captures(caps, base, devices=devices, derived=derived)
    for line in cleaned.report:
        log.info(line)
        if report:
            report(line)
    cols = np.flatnonzero(cleaned.captured)
    names = [DOF_NAMES[k] for k in cols]
    if report:
        report(f"fitting a {method} model of {len(cols)} DOFs to {cleaned.n_frames} frames of "
               f"{len(cleaned.recordings)} recording(s)")
    prior = np.linalg.inv(base.hessian())[np.ix_(cols, cols)]
    g = fit_gaussian(cleaned.recordings, cols, prior, seed=seed)
    warnings = [line for line in cleaned.report]
    if len(cols) == 1:
        warnings.append(f"only one DOF captured ({names[0]}): the fit sets its rest angle and "
                        "stiffness; every coupling comes from the base model")
    details = {"captured": names, "recordings": g.recordings, "lam": g.lam,
               "nu": None if np.isinf(g.nu) else g.nu, "cv": [
                   {"lam": r["lam"], "nu": None if np.isinf(r["nu"]) else r["nu"],
                    "rms_deg": r["rms_deg"]} for r in g.cv],
               "mean_deg": dict(zip(names, g.mean.tolist())),
               "sd_deg": dict(zip(names, np.sqrt(np.diag(g.cov)).tolist())),
               "dropped": dict(cleaned.dropped), "device_offsets_deg": {
                   dv: dict(zip(names, off)) for dv, off in g.offsets.items()}}
    prec = np.linalg.inv(g.cov)
    source = f"fitted ({method}, {cleaned.n_frames} frames)"
    options = {"lam": g.lam, "nu": None if np.isinf(g.nu) else g.nu, "seed": int(seed),
               "derived": derived}
    if method == "sparse":
        from .sparse import anatomical_pairs, chow_liu_pairs, spanning_forest, tree_precision

        sd = np.sqrt(np.diag(g.cov))
        corr = g.cov / np.outer(sd, sd)
        cand = anatomical_pairs(base, cols) if pairs == "anatomical" else \
            chow_liu_pairs(corr, min_abs_r)
        edges, dropped = spanning_forest(cand, corr)
        for i, j in dropped:
            warnings.append(f"pair {names[i]} ~ {names[j]} dropped: it would close a cycle of "
                            "couplings (a tree keeps the stronger pairs)")
        prec = tree_precision(g.cov, edges)
        details["pairs"] = [[names[i], names[j], float(corr[i, j])] for i, j in edges]
        options.update(pairs=pairs, min_abs_r=float(min_abs_r))
    kept = []
    for c in caps:
        r = next((r for r in cleaned.recordings if r.name == c.name), None)
        kept.append(0 if r is None else r.angles_deg.shape[0])
    prov = _provenance(caps, method, options, kept)
    model, info = encode(base, cols, g.mean, prec, sparse=method == "sparse", source=source,
                         provenance=prov)
    details.update(info)
    dt = time.perf_counter() - t0
    if report:
        report(f"fitted in {dt:.3f} s (shrinkage to the prior {g.lam:g}, between-recording "
               f"prior {details['nu'] if details['nu'] is not None else 'inf'})")
    return FitResult(model, [], warnings, None, cleaned.n_frames, dt, method, details)
