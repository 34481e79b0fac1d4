"""The contact-aware equilibrium: the energy minimum with capsules of different digits apart.

For one pin set the free DOFs ``x`` solve

    minimise ``1/2 x^T H_FF x - q^T x``  s.t.  ``lo <= x <= hi``  and  ``gap_k(x) >= 0``

for every capsule pair ``k`` (:data:`~.proxies.CONTACT_PAIRS`), with ``H`` and ``q`` those
of the pinned solver (built from ``model.hessian`` and ``model.rule_torque``), so the
answer is the same energy's constrained minimum, pins held exactly. Steps:

1. **Screen.** The posture without contact (today's exact box QP) is checked; if no pair
   overlaps it is the answer, unchanged to the last bit.
2. **Start on the free side.** Along the straight path in joint space from the flat hand
   (free DOFs at 0, inside their limits; pins as given) to that posture, the last of 16
   evenly spaced points before the first overlap is the start: there the pairs about to
   touch are still apart, so their closest-point normals say on which side each finger
   stays (a linearisation inside a deep overlap could push a finger through).
3. **SQP on linearised gaps.** At the current posture every pair closer than
   :data:`NEAR_M` becomes a row ``gap_k + grad_k . (x' - x) >= 0``; the QP with the
   limits is solved exactly (:mod:`.qp`), and the loop repeats until the step is below
   :data:`STEP_TOL_DEG` and no gap is below ``-GAP_TOL_M``. A fixed point satisfies the
   KKT conditions of the problem above: it is the constrained minimum, not a clamp.
4. **Pins that force an overlap.** When the rows cannot all hold (the pinned DOFs, or free
   ones at their limits, hold two fingers through each other) the QP is solved in the
   least-violation sense (:func:`.qp.elastic`); the pins are honoured and the overlapping
   digits are named in a warning.

Batches run every step on all rows at once; rows leave the loop as they converge.

Modules of the solve: this one (the entries the equilibrium calls, the caches, the
warnings), :mod:`.sqp` (:class:`ContactSolver`: screen, start, SQP loop, line search)
and :mod:`.subproblem` (the rows and the QP of one step). Every name is importable from
here as before the split; the tuning constants are read where they are defined.
"""

from __future__ import annotations

import weakref

import numpy as np

from ..errors import HandRigError
from ..skeleton import DOF_NAMES
from .distance import ProxyKinematics
from .proxies import HandProxies, default_proxies
from .sqp import (
    ARMIJO,
    CURVATURE_MAX,
    GAP_TOL_M,
    MAX_HALVINGS,
    MAX_SQP,
    MAX_SQP_LONG,
    PATH_STEPS,
    REPORT_M,
    RESET_FACTOR,
    RHO_ELASTIC,
    RHO_MIN,
    SHALLOW,
    STALL_TOL_DEG,
    STEP_TOL_DEG,
    ContactReport,
    ContactSolver,
)
from .subproblem import MAX_ENTRIES, MAX_ROWS, NEAR_M, PARALLEL_COS, PARALLEL_SEGMENTS

__all__ = ["ARMIJO", "CURVATURE_MAX", "ContactReport", "ContactSolver", "GAP_TOL_M",
           "MAX_ENTRIES", "MAX_HALVINGS", "MAX_ROWS", "MAX_SQP", "MAX_SQP_LONG",
           "NEAR_M", "PARALLEL_COS",
           "PARALLEL_SEGMENTS", "PATH_STEPS", "REPORT_M", "RESET_FACTOR", "RHO_ELASTIC",
           "RHO_MIN", "SHALLOW", "STALL_TOL_DEG", "STEP_TOL_DEG", "contact_solver",
           "forced_warnings", "kinematics", "refine_group", "refine_result", "resolve"]

_N = len(DOF_NAMES)


def resolve(avoid_contact):
    """The proxies meant by an ``avoid_contact`` argument, or ``None``.

    Parameters
    ----------
    avoid_contact : bool or HandProxies or None
        ``False``/``None``: no contact; ``True``: the default hand's capsules;
        :class:`HandProxies`: those.

    Returns
    -------
    HandProxies or None
    """
    if avoid_contact is None or avoid_contact is False:
        return None
    if avoid_contact is True:
        return default_proxies("R")
    if isinstance(avoid_contact, HandProxies):
        return avoid_contact
    raise HandRigError(f"expected True, False or HandProxies (fit_proxies); got "
                       f"{type(avoid_contact).__name__}", where="avoid_contact")


def kinematics(proxies):
    """The (cached) :class:`ProxyKinematics` of ``proxies``.

    Parameters
    ----------
    proxies : HandProxies

    Returns
    -------
    ProxyKinematics
    """
    kin = proxies.__dict__.get("_kinematics")
    if kin is None:
        kin = ProxyKinematics(proxies)
        object.__setattr__(proxies, "_kinematics", kin)
    return kin


_SOLVERS = weakref.WeakKeyDictionary()


def contact_solver(proxies, solver, use_limits):
    """The (cached) :class:`ContactSolver` of proxies, a pinned solver and a limit mode.

    Parameters
    ----------
    proxies : HandProxies
    solver : PinnedSolver
    use_limits : bool

    Returns
    -------
    ContactSolver
    """
    per = _SOLVERS.get(solver)
    if per is None:
        per = {}
        _SOLVERS[solver] = per
    key = (id(proxies), bool(use_limits))
    cs = per.get(key)
    if cs is None or cs.proxies is not proxies:
        cs = ContactSolver(kinematics(proxies), solver, use_limits)
        per[key] = cs
    return cs


def forced_warnings(report, n_rows=None):
    """Warning lines for digits the pins hold through each other.

    Parameters
    ----------
    report : ContactReport or None
    n_rows : int, optional
        Size of the batch (one line per digit pair with the row count); ``None`` for a
        single posture (the overlap in millimetres).

    Returns
    -------
    list of str
    """
    if report is None:
        return []
    worst = {}
    count = {}
    for over in report.forced:
        for pair, depth in over.items():
            worst[pair] = max(worst.get(pair, 0.0), depth)
            count[pair] = count.get(pair, 0) + 1
    out = []
    for (a, b), depth in sorted(worst.items()):
        if n_rows is None:
            out.append(f"contact: the pins hold the {a} and the {b} through each other "
                       f"({depth * 1e3:.2f} mm overlap of their capsules); honoured")
        else:
            out.append(f"contact: the pins hold the {a} and the {b} through each other in "
                       f"{count[(a, b)]} of {n_rows} postures (up to {depth * 1e3:.2f} mm); "
                       f"honoured")
    return out


def refine_result(res, proxies, solver, x_unc, use_limits):
    """Make a single :class:`~hand_rig.core.solver.PostureResult` contact-aware, in place.

    Parameters
    ----------
    res : PostureResult
        The box-QP answer (``res.angles`` is replaced where a pair overlaps).
    proxies : HandProxies
    solver : PinnedSolver
    x_unc : numpy.ndarray
        Shape ``(|F|,)``: the unconstrained free angles.
    use_limits : bool
    """
    cs = contact_solver(proxies, solver, use_limits)
    theta = res.angles
    if cs.kin.gaps_one(theta).min() >= 0.0:
        return
    f = solver.F
    x, bound, rep = cs.refine(x_unc[None], theta[f][None], res._active[f][None],
                              theta[solver.P][None], rows=np.zeros(1, dtype=np.int64))
    theta = theta.copy()
    theta[f] = x[0]
    active = np.zeros(_N, dtype=bool)
    active[f] = bound[0]
    res.angles = theta
    res._active = active
    res.contacts = rep.touching[0]
    extra = forced_warnings(rep)
    if extra:
        res.warnings = list(res.warnings) + extra


def refine_group(proxies, solver, use_limits, x_unc, theta, theta_p, at_limit, rows):
    """Make one pin group of :func:`~hand_rig.core.solver.solve_batch` contact-aware.

    Parameters
    ----------
    proxies : HandProxies
    solver : PinnedSolver
    use_limits : bool
    x_unc : numpy.ndarray
        Shape ``(n, |F|)`` unconstrained free angles of the group.
    theta : numpy.ndarray
        Shape ``(n, 25)`` the group's box-QP answers, updated in place.
    theta_p : numpy.ndarray
        Shape ``(n, |P|)``.
    at_limit : numpy.ndarray
        Shape ``(N, 25)`` of the whole batch, updated in place at ``rows``.
    rows : slice or numpy.ndarray
        The group's rows in the batch.

    Returns
    -------
    list of str
        Warnings (digits the pins hold through each other).
    """
    cs = contact_solver(proxies, solver, use_limits)
    f = solver.F
    bound = at_limit[rows][:, f]
    x, bound, rep = cs.refine(x_unc, theta[:, f], bound, theta_p)
    if rep is None:
        return []
    theta[:, f] = x
    sub = at_limit[rows]
    sub[:, f] = bound
    at_limit[rows] = sub
    return forced_warnings(rep, n_rows=theta.shape[0])
