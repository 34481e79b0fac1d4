"""Solver speed (issue 2) against a numpy loop and L-BFGS-B, on the same energy."""

from __future__ import annotations

import time

import numpy as np
import scipy.optimize

from hand_rig.core import DOF_NAMES, PostureModel

N_DOF = len(DOF_NAMES)
PINS = ("thumb.tm.flex", "thumb.mcp.flex", "middle.mcp.flex", "middle.pip.flex")


def _median_time(fn, repeat, number):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return float(np.median(times))


def _inputs(rng, n):
    tau = rng.normal(0.0, 40.0, (n, N_DOF))
    pins = {p: rng.uniform(0.0, 80.0, n) for p in PINS}
    return tau, pins


def run(quick=False):
    """Measure single and batch solves; see the module docstring.

    Parameters
    ----------
    quick : bool
        Smaller sizes.

    Returns
    -------
    list of dict
    """
    rng = np.random.default_rng(0)
    model = PostureModel.default()
    n_batch = 20_000 if quick else 200_000
    tau, pins = _inputs(rng, n_batch)
    one_pins = {p: float(v[0]) for p, v in pins.items()}
    rows = []

    # -- single solves --------------------------------------------------------------
    model.solve(torques=tau[0], pins=one_pins)
    t_free = _median_time(lambda: model.solve(torques=tau[0], pins=one_pins, use_limits=False),
                          9, 2000)
    # With limits: cycle through inputs so some hit limits (active set work) and some not.
    k = [0]
    singles = [({p: float(v[i]) for p, v in pins.items()}, tau[i]) for i in range(500)]

    def limited():
        pv, t = singles[k[0] % 500]
        k[0] += 1
        model.solve(torques=t, pins=pv, use_limits=True)

    t_lim = _median_time(limited, 9, 1000)
    active_share = np.mean([bool(model.solve(torques=t, pins=pv).at_limit) for pv, t in singles])

    # -- baselines on the same energy --------------------------------------------------
    h, g0 = model.hessian(), model.rule_torque()
    free = np.array([n not in PINS for n in DOF_NAMES])
    pidx = [DOF_NAMES.index(p) for p in PINS]
    n_loop = 2000 if quick else 10_000

    def numpy_loop(n):
        out = np.empty((n, N_DOF))
        hff, hfp = h[np.ix_(free, free)], h[np.ix_(free, ~free)]
        for i in range(n):
            tp = np.array([pins[p][i] for p in PINS])
            rhs = (tau[i] + g0)[free] - hfp @ tp
            out[i, free] = np.linalg.solve(hff, rhs)
            out[i, pidx] = tp
        return out

    t0 = time.perf_counter()
    ref_loop = numpy_loop(n_loop)
    t_loop = (time.perf_counter() - t0) / n_loop

    n_opt = 100 if quick else 400
    lo, hi = model.min_deg.copy(), model.max_deg.copy()

    def optimiser(n, options, shifted=False):
        xs, oks = [], []
        for i in range(n):
            tp = np.array([pins[p][i] for p in PINS])
            b_lo, b_hi = lo.copy(), hi.copy()
            b_lo[pidx] = b_hi[pidx] = tp
            g = tau[i] + g0
            # shifted: the same energy minus its unconstrained minimum, 1/2 (x-u)'H(x-u),
            # so the optimiser's relative-reduction test does not stop it at ~1e-6 deg.
            u = np.linalg.solve(h, g) if shifted else np.zeros(N_DOF)
            c = g - h @ u
            r = scipy.optimize.minimize(lambda x, c=c, u=u: 0.5 * (x - u) @ h @ (x - u) - c @ x,
                                        np.clip(0, b_lo, b_hi),
                                        jac=lambda x, c=c, u=u: h @ (x - u) - c,
                                        method="L-BFGS-B", bounds=list(zip(b_lo, b_hi)),
                                        options=options)
            # Converged = KKT holds to 1e-6 (projected gradient, torque units): where the
            # optimiser stops earlier its own error exceeds the 1e-6 deg being compared.
            gr = h @ r.x - g
            at_lo, at_hi = r.x <= b_lo + 1e-12, r.x >= b_hi - 1e-12
            pg = np.where(at_lo, np.minimum(gr, 0), np.where(at_hi, np.maximum(gr, 0), gr))
            pg[pidx] = 0.0
            xs.append(r.x)
            oks.append(bool(r.success) and float(np.abs(pg).max()) <= 1e-6)
        return np.array(xs), np.array(oks)

    # Speed baseline: the optimiser as people call it (default tolerances).
    t0 = time.perf_counter()
    optimiser(n_opt, {})
    t_opt = (time.perf_counter() - t0) / n_opt
    # Accuracy reference: the optimiser driven to convergence (tight tolerances).
    ref_opt, ok_opt = optimiser(n_opt, {"ftol": 0.0, "gtol": 1e-11, "maxiter": 100000,
                                        "maxcor": 30}, shifted=True)

    # -- batch --------------------------------------------------------------------------
    model.solve_batch(tau[:1000], pins={p: v[:1000] for p, v in pins.items()})

    def batch(use_limits):
        ts = []
        for _ in range(5):
            t0 = time.perf_counter()
            res = model.solve_batch(tau, pins=pins, use_limits=use_limits)
            ts.append(time.perf_counter() - t0)
        return n_batch / float(np.median(ts)), res

    rate_free, res_free = batch(False)
    rate_lim, res_lim = batch(True)
    err_loop = float(np.abs(res_free.angles_deg[:n_loop] - ref_loop).max())
    err_opt = float(np.abs(res_lim.angles_deg[:n_opt][ok_opt] - ref_opt[ok_opt]).max())
    share = float(res_lim.at_limit.any(axis=1).mean())

    rows.append(dict(name="single solve, 4 pins, no limits (median)", value=t_free * 1e6,
                     unit="µs", target="<= 20 µs", ok=t_free <= 20e-6,
                     baseline=f"numpy.linalg.solve per posture {t_loop * 1e6:.1f} µs",
                     note=""))
    rows.append(dict(name="single solve, 4 pins, limits, exact (median)", value=t_lim * 1e6,
                     unit="µs", target="<= 100 µs", ok=t_lim <= 100e-6,
                     baseline=f"L-BFGS-B {t_opt * 1e6:.0f} µs",
                     note=f"{active_share:.0%} of these inputs end with a DOF at a limit"))
    rows.append(dict(name=f"batch of {n_batch:,}, no limits", value=rate_free,
                     unit="postures/s", target=">= 2,000,000 and >= 15x loop",
                     ok=rate_free >= 2e6 and rate_free * t_loop >= 15,
                     baseline=f"numpy loop {1 / t_loop:,.0f}/s (x{rate_free * t_loop:.1f})",
                     note=f"max |diff| vs loop {err_loop:.1e} deg"))
    rows.append(dict(name=f"batch of {n_batch:,}, limits, exact", value=rate_lim,
                     unit="postures/s", target=">= 100,000 and >= 25x L-BFGS-B",
                     ok=rate_lim >= 1e5 and rate_lim * t_opt >= 25,
                     baseline=f"L-BFGS-B {1 / t_opt:,.0f}/s (x{rate_lim * t_opt:.0f})",
                     note=f"{share:.0%} of rows at a limit"))
    rows.append(dict(name="agreement with L-BFGS-B where it converges", value=err_opt,
                     unit="deg (max)", target="<= 1e-6 deg", ok=err_opt <= 1e-6,
                     baseline=f"{int(ok_opt.sum())}/{n_opt} optimiser runs converged",
                     note="reference: ftol 0, gtol 1e-11, maxcor 30, converged = projected "
                          "gradient <= 1e-6; the speed baseline uses default options"))
    return rows
