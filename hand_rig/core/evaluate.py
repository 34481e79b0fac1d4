"""How good is a posture model? Held-out prediction of captured postures.

The paper's use of the model (§5): the angles of a few joints are given (thumb and
middle finger) and the model determines the rest. So for each captured frame the
DOFs of a *pin preset* are pinned to their captured values, the model's
equilibrium (Eq. 15, zero direct torque, joint limits on) predicts the free DOFs,
and the error against the captured free DOFs is measured: RMS and 95th percentile
of ``|predicted - captured|`` in degrees, over every (frame, free DOF) cell that was
captured.

Baselines on the same frames and cells:

* ``rest``: every free DOF at 0 (the rig's rest posture, a flat hand);
* ``mean``: the mean posture of the training frames;
* ``linear``: a least-squares linear regression from the pinned DOFs (and a
  constant) to each free DOF, fitted on the training frames. It is the best
  *linear* predictor for data like the training data; the posture model has
  springs and limits and is not tuned for this one task, so it is a high bar.

Cross-validation (:func:`cross_validate`) fits the model and the baselines on some
files (``"file"``: leave one file out) or cycles (``"cycle"``: leave cycle ``k`` of
every file out; ``"block"``: the same with 3 contiguous blocks of frames, for
captures without cycle numbers) and evaluates on the rest.
"""

from __future__ import annotations

import logging

import numpy as np

from .capture import Capture
from .errors import HandRigError
from .skeleton import DOF_NAMES

log = logging.getLogger(__name__)

_N = len(DOF_NAMES)
_IDX = {n: i for i, n in enumerate(DOF_NAMES)}
FINGERS = ("index", "middle", "ring", "little")

#: Pin presets: DOFs given per frame.
PIN_PRESETS = {
    # The paper's experiments: angles of the thumb and the middle finger given.
    "paper": tuple(n for n in DOF_NAMES if n.startswith(("thumb.", "middle."))),
    # One DOF per digit: its MCP flexion.
    "one-per-finger": tuple(f"{d}.mcp.flex" for d in ("thumb",) + FINGERS),
    # The proximal joints only: thumb TM and every finger MCP (flexion and abduction).
    "proximal-only": ("thumb.tm.flex", "thumb.tm.abd")
                     + tuple(f"{f}.mcp.{a}" for f in FINGERS for a in ("flex", "abd")),
}
METHODS = ("model", "rest", "mean", "linear")
CV_MODES = ("auto", "file", "cycle", "block", "none")
#: Blocks per capture of the ``"block"`` cross-validation.
BLOCKS = 3


def pin_dofs(spec):
    """DOFs pinned by a preset name or a comma-separated list of DOF names.

    Parameters
    ----------
    spec : str or sequence of str
        A key of :data:`PIN_PRESETS` or DOF names.

    Returns
    -------
    tuple of str
    """
    if isinstance(spec, str):
        if spec in PIN_PRESETS:
            return PIN_PRESETS[spec]
        spec = [s.strip() for s in spec.split(",") if s.strip()]
        if not spec:
            raise HandRigError("no DOF given", where="pins")
    names = tuple(spec)
    for n in names:
        if n not in _IDX:
            raise HandRigError(f"unknown preset or DOF {n!r}; presets: "
                               f"{', '.join(PIN_PRESETS)}", where="pins")
    if len(set(names)) != len(names):
        raise HandRigError("a DOF is listed twice", where="pins")
    if len(names) == _N:
        raise HandRigError("every DOF is pinned: nothing left to predict", where="pins")
    return names


def _stats(err):
    a = np.abs(err)
    if a.size == 0:
        return {"rms_deg": None, "p95_deg": None, "n": 0}
    return {"rms_deg": float(np.sqrt(np.mean(a * a))), "p95_deg": float(np.percentile(a, 95)),
            "n": int(a.size)}


class Baselines:
    """The mean and linear-regression baselines, fitted on training frames.

    Parameters
    ----------
    train : numpy.ndarray
        Shape ``(N, 25)`` degrees, NaN allowed.
    pinned : sequence of str
        The pinned DOFs.
    """

    def __init__(self, train, pinned):
        train = np.asarray(train, dtype=np.float64)
        self.P = np.array([_IDX[n] for n in pinned], dtype=np.int64)
        self.F = np.array([k for k in range(_N) if k not in set(self.P.tolist())])
        mean = np.zeros(_N)
        cols = np.isfinite(train).any(axis=0)
        mean[cols] = np.nanmean(train[:, cols], axis=0)
        self.mean = mean
        # Linear regression per free DOF on rows with every pin and that DOF captured.
        self.coef = np.zeros((self.P.size + 1, _N))
        self.coef[-1] = self.mean
        rows = np.isfinite(train[:, self.P]).all(axis=1)
        design = np.column_stack([train[rows][:, self.P], np.ones(int(rows.sum()))])
        for k in self.F:
            y = train[rows, k]
            ok = np.isfinite(y)
            if ok.sum() > self.P.size + 1:
                self.coef[:, k] = np.linalg.lstsq(design[ok], y[ok], rcond=None)[0]

    def predict(self, method, test):
        """Predicted angles of the test frames, shape ``(N, 25)``.

        Parameters
        ----------
        method : {"rest", "mean", "linear"}
            Baseline.
        test : numpy.ndarray
            Shape ``(N, 25)``; pinned columns finite.

        Returns
        -------
        numpy.ndarray
        """
        n = test.shape[0]
        if method == "rest":
            return np.zeros((n, _N))
        if method == "mean":
            return np.tile(self.mean, (n, 1))
        design = np.column_stack([test[:, self.P], np.ones(n)])
        return design @ self.coef


def predict_model(model, test, pinned):
    """The model's prediction of the free DOFs with the pinned ones given.

    Parameters
    ----------
    model : PostureModel
        The model.
    test : numpy.ndarray
        Shape ``(N, 25)`` captured angles; the pinned columns must be finite.
    pinned : sequence of str
        The pinned DOFs.

    Returns
    -------
    numpy.ndarray
        Shape ``(N, 25)``.
    """
    cols = [_IDX[n] for n in pinned]
    pins = np.full(test.shape, np.nan)
    pins[:, cols] = test[:, cols]
    return model.solve_batch(None, pins=pins).angles_deg


def _errors(pred, test, free):
    truth = test[:, free]
    err = pred[:, free] - truth
    return err[np.isfinite(truth)]


def _usable(test, pinned, where):
    cols = [_IDX[n] for n in pinned]
    ok = np.isfinite(test[:, cols]).all(axis=1)
    if not ok.any():
        missing = [n for n, c in zip(pinned, cols) if not np.isfinite(test[:, c]).any()]
        raise HandRigError("no frame has every pinned DOF captured" +
                           (f" ({missing[0]} is not in the capture)" if missing else ""),
                           where=where)
    return ok


def evaluate(model, test, train, pins="paper", where="test"):
    """Prediction error of a model and the baselines on test frames.

    Parameters
    ----------
    model : PostureModel
        The model evaluated.
    test : numpy.ndarray
        Shape ``(N, 25)`` held-out captured angles (degrees).
    train : numpy.ndarray
        Shape ``(M, 25)`` training angles for the mean and linear baselines.
    pins : str or sequence of str
        Pin preset or DOFs.
    where : str
        Name for messages.

    Returns
    -------
    dict
        ``{"pins": [...], "frames": n, "skipped_frames": k, "methods": {method:
        {"rms_deg", "p95_deg", "n"}}, "per_dof": {method: {dof: rms}}}``.
    """
    pinned = pin_dofs(pins)
    errs, per_dof, frames, skipped = _fold(model, test, train, pinned, where)
    return _summary(pinned, errs, per_dof, frames, skipped)


def _fold(model, test, train, pinned, where):
    test = np.asarray(test, dtype=np.float64)
    ok = _usable(test, pinned, where)
    test_ok = test[ok]
    base = Baselines(train, pinned)
    errs, per_dof = {}, {}
    for m in METHODS:
        pred = predict_model(model, test_ok, pinned) if m == "model" else \
            base.predict(m, test_ok)
        errs[m] = _errors(pred, test_ok, base.F)
        per_dof[m] = [(pred[:, k] - test_ok[:, k])[np.isfinite(test_ok[:, k])] for k in base.F]
    return errs, (base.F, per_dof), int(ok.sum()), int((~ok).sum())


def _summary(pinned, errs, per_dof, frames, skipped, folds=None):
    free, per = per_dof
    out = {"pins": list(pinned), "frames": frames, "skipped_frames": skipped,
           "methods": {m: _stats(errs[m]) for m in METHODS},
           "per_dof": {m: {DOF_NAMES[k]: _stats(e)["rms_deg"] for k, e in zip(free, per[m])}
                       for m in METHODS}}
    if folds is not None:
        out["folds"] = folds
    return out


def _groups(captures, cv):
    if cv == "auto":
        cv = "file" if len(captures) >= 2 else "cycle"
    if cv == "file":
        if len(captures) < 2:
            raise HandRigError("leave-one-file-out needs at least 2 files", where="cv")
        return cv, [(c.name, [i == j for j in range(len(captures))])
                    for i, c in enumerate(captures)]
    cycles = sorted({int(v) for c in captures for v in np.unique(c.cycle)})
    if len(cycles) < 2:
        raise HandRigError("cross-validation by cycle needs a 'cycle' column with at least 2 "
                           "cycles (or give several files; or --cv block)", where="cv")
    return cv, [(f"cycle {k}", k) for k in cycles]


def as_blocks(captures, n_blocks=BLOCKS):
    """Copies of captures whose ``cycle`` is one of ``n_blocks`` contiguous blocks.

    For captures without cycle information (a BVH clip, an action): cross-validation
    by "cycle" then holds out one block of consecutive frames of every file.

    Parameters
    ----------
    captures : sequence of Capture
        The captures.
    n_blocks : int
        Blocks per capture.

    Returns
    -------
    list of Capture
    """
    out = []
    for c in captures:
        if c.n_frames < n_blocks:
            raise HandRigError(f"{c.n_frames} frames cannot make {n_blocks} blocks",
                               where=c.name)
        blocks = (np.arange(c.n_frames) * n_blocks) // c.n_frames
        out.append(Capture(c.name, c.angles_deg, c.frame, blocks, c.time, list(c.warnings)))
    return out


def cross_validate(captures, pins="paper", cv="auto", rules=None, base=None,
                   weighting="precision", report=None, **fit_options):
    """Fit on some files or cycles, predict the others; pooled errors of all folds.

    Parameters
    ----------
    captures : sequence of Capture
        At least two files, or files with a ``cycle`` column.
    pins : str or sequence of str
        Pin preset or DOFs.
    cv : {"auto", "file", "cycle", "block"}
        Fold scheme: leave one file out; leave cycle ``k`` of every file out; leave
        block ``k`` of 3 contiguous blocks of every file out (``auto``: by file if
        there are several files, else by cycle, else by block).
    rules : sequence of Constraint, optional
        Rule set fitted in each fold (default: the rules of ``base``).
    base : PostureModel, optional
        Stiffness and limits (default: the built-in model).
    weighting : str
        Weight scheme of :func:`hand_rig.core.fit.fit_model`.
    report : callable, optional
        ``report(message)`` progress lines (one per fold).
    **fit_options
        Passed to :func:`hand_rig.core.fit.fit_model`.

    Returns
    -------
    dict
        As :func:`evaluate`, plus ``"cv"`` and ``"folds"`` (per-fold method RMS).
    """
    from .fit import fit_model

    if cv not in CV_MODES or cv == "none":
        raise HandRigError(f"cv must be one of auto, file, cycle, block; got {cv!r}",
                           where="cv")
    pinned = pin_dofs(pins)
    if cv == "block" or (cv == "auto" and len(captures) == 1
                         and len(np.unique(captures[0].cycle)) < 2):
        captures = as_blocks(captures)
        cv = "cycle"
        block = True
    else:
        block = False
    mode, groups = _groups(captures, cv)
    all_err = {m: [] for m in METHODS}
    all_dof = None
    folds = []
    frames = skipped = 0
    for g, (label, sel) in enumerate(groups):
        if mode == "file":
            test = np.concatenate([c.angles_deg for c, s in zip(captures, sel) if s])
            train = [c for c, s in zip(captures, sel) if not s]
        else:
            test = np.concatenate([c.angles_deg[c.cycle == sel] for c in captures])
            train = [c.subset(c.cycle != sel) for c in captures]
            train = [c for c in train if c.n_frames]
        if test.shape[0] == 0 or not train:
            continue
        fitted = fit_model(train, rules=rules, base=base, weighting=weighting,
                           **fit_options).model
        errs, per_dof, n_ok, n_skip = _fold(fitted, test, np.concatenate(
            [c.angles_deg for c in train]), pinned, label)
        frames += n_ok
        skipped += n_skip
        for m in METHODS:
            all_err[m].append(errs[m])
        if all_dof is None:
            all_dof = (per_dof[0], {m: [list() for _ in per_dof[0]] for m in METHODS})
        for m in METHODS:
            for j, e in enumerate(per_dof[1][m]):
                all_dof[1][m][j].append(e)
        fold = {"held_out": label, "frames": n_ok,
                "rms_deg": {m: _stats(errs[m])["rms_deg"] for m in METHODS}}
        folds.append(fold)
        if report:
            report(f"fold {g + 1}/{len(groups)} ({label}): " + ", ".join(
                f"{m} {fold['rms_deg'][m]:.2f}" for m in METHODS if fold["rms_deg"][m] is not None)
                + " deg RMS")
    if not folds:
        raise HandRigError("no fold had both training and test frames", where="cv")
    errs = {m: np.concatenate(all_err[m]) for m in METHODS}
    per = (all_dof[0], {m: [np.concatenate(x) for x in all_dof[1][m]] for m in METHODS})
    out = _summary(pinned, errs, per, frames, skipped, folds)
    out["cv"] = "block" if block else mode
    return out


def format_table(result):
    """Markdown table of an evaluation result.

    Parameters
    ----------
    result : dict
        From :func:`evaluate` or :func:`cross_validate`.

    Returns
    -------
    str
    """
    lines = ["| method | RMS (deg) | 95th pct (deg) | cells |", "|---|---:|---:|---:|"]
    names = {"model": "posture model", "rest": "rest posture (all 0)",
             "mean": "training mean", "linear": "linear regression"}
    for m in METHODS:
        s = result["methods"][m]
        rms = "-" if s["rms_deg"] is None else f"{s['rms_deg']:.2f}"
        p95 = "-" if s["p95_deg"] is None else f"{s['p95_deg']:.2f}"
        lines.append(f"| {names[m]} | {rms} | {p95} | {s['n']} |")
    return "\n".join(lines) + "\n"
