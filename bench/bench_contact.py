"""Contact-aware equilibrium (issue 16) against today's solve with limits, in one run.

Inputs: the dataset sampler's postures (default config, seed 11; torques and pins drawn
as the sampler draws them), with the capsules fitted to the sample-scan skin (what the
default rendered dataset keeps apart). The single-solve rows time ``model.solve(...,
avoid_contact=proxies)`` against ``model.solve(...)`` on the same inputs, interleaved
(alternating rounds, minimum of each: the least disturbed); inputs are split into those
whose solve has no overlap (the contact solve only checks) and those in contact. The
batch row solves one pin set (no pins: the sampler's torques) as ``solve_batch``, with
and without contact, same run.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from hand_rig.core import PostureModel
from hand_rig.core.contact import fit_proxies
from hand_rig.core.contact.solve import kinematics
from hand_rig.core.dataset.config import parse_config
from hand_rig.core.dataset.sampler import Sampler


def _proxies():
    from pathlib import Path

    from hand_rig.core.skin.pipeline import build_skin

    scans = Path(__file__).resolve().parent.parent / "samples" / "scans"
    res = build_skin(scans / "palmar.npz", scans / "dorsal.npz", scans / "skeleton.json")
    return fit_proxies(res.skeleton, vertices=res.mesh.vertices, labels=res.mesh.labels)


class _StopCount(logging.Handler):
    """Counts the rows the contact solve reports as needing more than MAX_SQP steps
    (``long``) and as not converged after MAX_SQP_LONG (``stopped``)."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.long = self.stopped = 0

    def emit(self, record):
        if "needed more than" in record.msg:
            self.long += int(record.args[0])
        elif "did not converge" in record.msg:
            self.stopped += int(record.args[0])


def _interleaved(fa, fb, items, rounds):
    ta, tb = [], []
    for _ in range(rounds):
        for f, out in ((fa, ta), (fb, tb)):
            t0 = time.perf_counter()
            for it in items:
                f(it)
            out.append((time.perf_counter() - t0) / len(items))
    return min(ta), min(tb)


def run(quick=False):
    """Measure; see the module docstring.

    Parameters
    ----------
    quick : bool
        Fewer postures.

    Returns
    -------
    list of dict
    """
    model = PostureModel.default()
    px = _proxies()
    kin = kinematics(px)
    smp = Sampler(parse_config({"posture": {"avoid_contact": False}}), model)
    n = 200 if quick else 600
    samples = [smp.draw(11, i) for i in range(n)]
    apart, touching = [], []
    for s in samples:
        (touching if kin.gaps(s.pose[6:]).min() < 0 else apart).append((s.torques, s.pins))

    def plain(it):
        model.solve(torques=it[0], pins=it[1])

    def contact(it):
        model.solve(torques=it[0], pins=it[1], avoid_contact=px)

    for it in apart[:20] + touching[:20]:  # warm the per-pin-set caches of both
        plain(it)
        contact(it)
    rounds = 3 if quick else 5
    t0_free, t1_free = _interleaved(plain, contact, apart, rounds)
    t0_c, t1_c = _interleaved(plain, contact, touching[: 60 if quick else 200], rounds)
    rows = [
        {"name": "contact: single solve, no fingers touching / today's solve with limits",
         "value": t1_free / t0_free, "unit": "x", "target": "<= 1.5x",
         "baseline": f"today {t0_free * 1e6:.1f} µs, contact-aware {t1_free * 1e6:.1f} µs",
         "ok": t1_free / t0_free <= 1.5,
         "note": f"{len(apart)} of {n} dataset postures (seed 11) have no overlap; the answer "
                 "is today's, bit for bit"},
        {"name": "contact: single solve, in contact / today's solve with limits",
         "value": t1_c / t0_c, "unit": "x", "target": "<= 10x",
         "baseline": f"today {t0_c * 1e6:.1f} µs, contact-aware {t1_c * 1e3:.2f} ms",
         "ok": t1_c / t0_c <= 10.0,
         "note": f"{len(touching)} of {n} dataset postures overlap without contact"},
    ]
    nb = 4000 if quick else 20_000
    big = Sampler(parse_config({"posture": {"avoid_contact": False, "pins": [0, 0]}}), model)
    tau = np.array([big.draw(11, i).torques for i in range(nb)])
    model.solve_batch(tau[:200], avoid_contact=px)
    stopped = _StopCount()
    log = logging.getLogger("hand_rig.core.contact.sqp")
    level = log.level
    log.addHandler(stopped)
    log.setLevel(logging.INFO)
    tb0, tb1 = [], []
    for _ in range(2 if quick else 3):
        t0 = time.perf_counter()
        r0 = model.solve_batch(tau)
        tb0.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        r1 = model.solve_batch(tau, avoid_contact=px)
        tb1.append(time.perf_counter() - t0)
    log.removeHandler(stopped)
    log.setLevel(level)
    rate0, rate1 = nb / min(tb0), nb / min(tb1)
    share = float((np.abs(r1.angles_deg - r0.angles_deg).max(axis=1) > 0).mean())
    worst = float(kin.gaps(r1.angles_deg).min())
    rows.append({"name": f"contact: batch of {nb:,} with contact", "value": rate1,
                 "unit": "postures/s", "target": ">= 20,000",
                 "baseline": f"without contact {rate0:,.0f}/s", "ok": rate1 >= 20_000,
                 "note": f"{share:.0%} of rows in contact; smallest gap {worst * 1e9:.2f} nm; "
                         f"{stopped.long // len(tb1)} rows needed more than 40 SQP steps, "
                         f"{stopped.stopped // len(tb1)} not converged in 100"})
    return rows


if __name__ == "__main__":
    for row in run(quick=True):
        print(row)
