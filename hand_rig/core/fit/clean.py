"""Cleaning real captures before a fit: repeats, spikes, lost tracking, dead columns.

Real captures are noisy (docs/fitting.md, "What the fit assumes"). Before a fit each
capture goes through :func:`clean_captures`, which drops, with one report line per
capture and reason:

* **empty rows** (no DOF captured);
* **repeated frames**: a row identical to the previous one in every captured DOF
  (trackers at 100+ Hz resend the last hand when no new image came; a repeat is not a
  second observation of the posture);
* **lost tracking**: a row with a DOF further than ``outside_deg`` beyond the base
  model's joint limits (no hand bends that far; the tracker lost the hand);
* **spikes**: a row where some DOF jumps by more than ``spike_deg`` away from both
  neighbours while the neighbours agree with each other (a one-frame glitch, not a
  motion: a real fast motion changes monotonically or turns over several frames).
  Only DOFs sampled densely enough to tell a glitch from a motion are tested: those
  whose median change between consecutive frames is below ``spike_deg / 8`` (a
  100 Hz tracker moves a finger well under a degree per frame; frames sampled far
  apart, or shuffled, are left alone).

A column can also be **derived, not measured**: a device without a sensor for a joint
fills it from another one (Leap Motion's hand model sets every DIP equal to its PIP and
the thumb's MCP equal to its IP; some gloves write the little finger's DIP as 0.63 x its
PIP). Such a column is an exact affine function of another column of the same digit in
the same recording (residual below ``DERIVED_REL`` of its spread, i.e. a correlation
above 0.9998; Leap's copies leave 0.001-1.3 %, measured joints even in a one-synergy
fist cycle 2.8 % or more, and across digits a fist's joints can be that collinear, so
only pairs within a digit are tested). Each is reported (one line naming the rule). Its
cells are not observations of the hand, but they are what the device will report again,
so what a fit does with them depends on the model's use (``derived``):

* ``"keep"`` (the fit's default): fitted as recorded. The model completes that device's
  recordings as the device writes them (Leap's DIP = PIP included): what a held-out
  recording of the same device scores, and what replaying that device shows.
* ``"drop"``: blanked in that recording, the more distal DOF of the pair being the one
  dropped; a DOF no recording measures keeps the base model's springs and couplings
  (for a DIP: the anatomical DIP-PIP coupling). For a model meant for other devices and
  hands: the shipped default model is fitted this way (docs/fitting.md has the figures).

A DOF is *captured* when some recording has it in at least ``MIN_FRAMES`` frames and
it moves by at least ``min_range_deg``; a column that is all-NaN or constant is
reported and treated as absent (the base model keeps it). Too little data for the
DOFs that remain is a named error, not a singular matrix.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import HandRigError
from ..skeleton import DOF_NAMES

_N = len(DOF_NAMES)
_DIGIT = [n.split(".")[0] for n in DOF_NAMES]
#: Degrees beyond a joint limit at which a frame counts as lost tracking.
OUTSIDE_DEG = 30.0
#: A one-frame jump larger than this (degrees) away from both neighbours is a spike.
SPIKE_DEG = 25.0
#: A DOF that moves less than this (degrees) over every capture is not fitted.
MIN_RANGE_DEG = 1.0
#: Fewest frames a DOF needs (over all captures) to count as captured.
MIN_FRAMES = 3
#: A column whose residual from an affine function of another column is below this
#: fraction of its spread is derived from it, not measured.
DERIVED_REL = 0.02
#: Fewest frames (both columns finite) to call a column derived.
DERIVED_MIN_FRAMES = 20
#: What a fit does with a derived column: leave it out, or fit it as recorded.
DERIVED_MODES = ("drop", "keep")


@dataclass
class Recording:
    """One cleaned capture.

    Attributes
    ----------
    name : str
        Where it came from.
    angles_deg : numpy.ndarray
        Shape ``(n, 25)`` degrees, NaN where not captured.
    device : str
        Calibration group: recordings of one device share their joint-angle zeros.
    """

    name: str
    angles_deg: np.ndarray
    device: str = ""


@dataclass
class Cleaned:
    """Result of :func:`clean_captures`.

    Attributes
    ----------
    recordings : list of Recording
        Non-empty cleaned recordings.
    captured : numpy.ndarray
        Shape ``(25,)`` bool, the DOFs the fit estimates.
    report : list of str
        One line per capture and reason for what was dropped, and per DOF not fitted.
    dropped : dict
        Reason -> number of frames dropped.
    """

    recordings: list
    captured: np.ndarray
    report: list = field(default_factory=list)
    dropped: dict = field(default_factory=dict)

    @property
    def n_frames(self):
        """Frames kept, over all recordings."""
        return int(sum(r.angles_deg.shape[0] for r in self.recordings))


def _spikes(x, spike_deg):
    """Rows (of ``x``, shape ``(n, k)``) that are one-frame spikes in some column."""
    out = np.zeros(x.shape[0], dtype=bool)
    if x.shape[0] < 3:
        return out
    diffs = np.abs(np.diff(x[::max(1, x.shape[0] // 2000)], axis=0))  # <= ~2000 steps
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
        step = np.nanmedian(diffs, axis=0)
    dense = np.isfinite(step) & (step < spike_deg / 8.0)
    if not dense.any():
        return out
    x = x[:, dense]
    with np.errstate(invalid="ignore"):
        a = x[1:-1] - x[:-2]
        b = x[1:-1] - x[2:]
        across = np.abs(x[2:] - x[:-2])
        spike = (np.abs(a) > spike_deg) & (np.abs(b) > spike_deg) & (np.sign(a) == np.sign(b)) \
            & (across < 0.5 * spike_deg)
    out[1:-1] = spike.any(axis=1)
    return out


def _repeats(x):
    """Rows identical to the previous row in every column (NaN equal to NaN)."""
    out = np.zeros(x.shape[0], dtype=bool)
    if x.shape[0] > 1:
        same = (x[1:] == x[:-1]) | (np.isnan(x[1:]) & np.isnan(x[:-1]))
        out[1:] = same.all(axis=1)
    return out


def derived_columns(x, min_range_deg=MIN_RANGE_DEG, rel=DERIVED_REL):
    """Columns of one recording that are exact affine functions of an earlier one of its digit.

    Parameters
    ----------
    x : numpy.ndarray
        Shape ``(n, 25)`` degrees, NaN where not captured.
    min_range_deg : float
        Columns that move less than this are left to the dead-column test.
    rel : float
        Largest residual standard deviation, as a fraction of the column's.

    Returns
    -------
    list of tuple
        ``(k, j, slope, offset, residual_deg)``: column ``k`` is ``slope * x[:, j] +
        offset`` (``j < k``: the more proximal DOF is kept), in DOF order.
    """
    out, gone = [], set()
    fin = np.isfinite(x)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
        rng = np.nanmax(x, axis=0) - np.nanmin(x, axis=0) if x.shape[0] else np.zeros(_N)
    moving = np.flatnonzero(np.nan_to_num(rng) >= min_range_deg)
    # Pairwise moments over the frames that have both columns, for every pair at once
    # (a few matrix products; columns are centred first so nothing cancels).
    m = fin[:, moving].astype(np.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmean(x[:, moving], axis=0) if x.shape[0] else np.zeros(moving.size)
        c = np.where(fin[:, moving], x[:, moving] - centre, 0.0)
    n_pair = m.T @ m
    s1 = c.T @ m  # [a, b]: sum of column a over the frames that have a and b
    s2 = (c * c).T @ m
    cross = c.T @ c
    pos = {int(col): i for i, col in enumerate(moving)}
    for k in moving:
        for j in moving:
            if j >= k or j in gone or _DIGIT[j] != _DIGIT[k]:
                continue
            a, b = pos[int(j)], pos[int(k)]
            n = n_pair[a, b]
            if n < DERIVED_MIN_FRAMES:
                continue
            mj, mk = s1[a, b] / n, s1[b, a] / n
            vj, vk = s2[a, b] / n - mj * mj, s2[b, a] / n - mk * mk
            if vj <= 1e-12 or vk <= 1e-12:
                continue
            cjk = cross[a, b] / n - mj * mk
            slope = float(cjk / vj)
            offset = float(mk + centre[b] - slope * (mj + centre[a]))
            resid = float(np.sqrt(max(vk - cjk * cjk / vj, 0.0)))
            sk = float(np.sqrt(vk))
            if resid < rel * sk:
                out.append((int(k), int(j), slope, offset, resid))
                gone.add(int(k))
                break
    return out


def _derived_line(name, k, j, slope, offset, resid, kept=False):
    rule = (f"(= {slope:.3f} x {DOF_NAMES[j]} {offset:+.2f} deg, residual {resid:.2g} deg)")
    if kept:
        return (f"{name}: {DOF_NAMES[k]} looks derived, not measured {rule}: fitted as "
                "recorded (--derived drop leaves it out)")
    return f"{name}: {DOF_NAMES[k]} not used: derived, not measured {rule}"


def blank_derived(captures):
    """The captures with their derived columns blanked (:func:`derived_columns`).

    What a held-out evaluation scores must be measured: a derived column holds the
    device's rule, not the hand (``evaluate --measured-only``; by default
    the evaluation scores every cell as recorded).

    Parameters
    ----------
    captures : sequence of hand_rig.core.capture.Capture

    Returns
    -------
    captures : list of Capture
        Copies where a column was blanked; the others as given.
    report : list of str
        One line per capture and derived column.
    """
    from dataclasses import replace

    out, report = [], []
    for cap in captures:
        x = np.asarray(cap.angles_deg, dtype=np.float64)
        found = derived_columns(x)
        if found:
            x = x.copy()
            for k, j, slope, offset, resid in found:
                report.append(_derived_line(cap.name, k, j, slope, offset, resid))
                x[:, k] = np.nan
            cap = replace(cap, angles_deg=x)
        out.append(cap)
    return out, report


def clean_captures(captures, base, devices=None, outside_deg=OUTSIDE_DEG, spike_deg=SPIKE_DEG,
                   min_range_deg=MIN_RANGE_DEG, derived="drop"):
    """Drop what a fit must not see; decide which DOFs are captured.

    Parameters
    ----------
    captures : sequence of hand_rig.core.capture.Capture
        The recordings.
    base : PostureModel
        Its joint limits define lost tracking.
    devices : sequence of str, optional
        A calibration group per capture (default: one group for all).
    outside_deg, spike_deg, min_range_deg : float
        Thresholds (module docstring).
    derived : {"drop", "keep"}
        What to do with a column a device derived from another
        (:func:`derived_columns`): blank it (``"drop"``), or fit it as recorded with a
        report line (``"keep"``: a model of *that device's* output, which reproduces its
        rule).

    Returns
    -------
    Cleaned

    Raises
    ------
    HandRigError
        No capture, no usable frame, no DOF that moves, or fewer frames than the
        fit has parameters.
    """
    if not captures:
        raise HandRigError("no capture given", where="captures")
    if derived not in DERIVED_MODES:
        raise HandRigError(f"derived must be one of {', '.join(DERIVED_MODES)}; got "
                           f"{derived!r}", where="derived")
    if devices is not None and len(devices) != len(captures):
        raise HandRigError(f"expected one device per capture ({len(captures)}); got "
                           f"{len(devices)}", where="devices")
    report, dropped, recs = [], {}, []
    lo = base.min_deg - outside_deg
    hi = base.max_deg + outside_deg

    def note(name, reason, mask, detail=""):
        k = int(mask.sum())
        if k:
            dropped[reason] = dropped.get(reason, 0) + k
            report.append(f"{name}: dropped {k} of {mask.size} frames: {reason}{detail}")

    for i, cap in enumerate(captures):
        x = np.asarray(cap.angles_deg, dtype=np.float64)
        name = cap.name
        drop = np.zeros(x.shape[0], dtype=bool)
        empty = ~np.isfinite(x).any(axis=1)
        note(name, "no DOF captured", empty)
        drop |= empty
        rep = _repeats(x) & ~drop
        note(name, "repeated frame (identical to the one before)", rep)
        drop |= rep
        with np.errstate(invalid="ignore"):
            far = (x < lo) | (x > hi)
        lost = far.any(axis=1) & ~drop
        if lost.any():
            r, k = np.argwhere(far & lost[:, None])[0]
            v = x[r, k]
            edge = base.min_deg[k] if v < base.min_deg[k] else base.max_deg[k]
            note(name, "lost tracking", lost,
                 f" (e.g. {DOF_NAMES[k]} {v:.0f} deg, {abs(v - edge):.0f} deg beyond its "
                 f"limit {edge:g})")
        drop |= lost
        keep = ~drop
        spikes = np.zeros_like(drop)
        spikes[keep] = _spikes(x[keep], spike_deg)
        note(name, f"one-frame spike (> {spike_deg:g} deg away from both neighbours)", spikes)
        drop |= spikes
        if drop.all():
            report.append(f"{name}: no frame left; not used")
            continue
        x = x[~drop].copy()
        for k, j, slope, offset, resid in derived_columns(x, min_range_deg):
            report.append(_derived_line(name, k, j, slope, offset, resid, derived == "keep"))
            if derived == "drop":
                x[:, k] = np.nan
        recs.append(Recording(name, x, "" if devices is None else str(devices[i])))
    if not recs:
        raise HandRigError("no usable frame in any capture", where="captures")
    allx = np.concatenate([r.angles_deg for r in recs])
    counts = np.isfinite(allx).sum(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
        rng = np.nanmax(allx, axis=0) - np.nanmin(allx, axis=0)
    captured = (counts >= MIN_FRAMES) & (np.nan_to_num(rng) >= min_range_deg)
    for k in np.flatnonzero((counts > 0) & ~captured):
        why = (f"only {int(counts[k])} frame(s)" if counts[k] < MIN_FRAMES else
               f"never moves (range {rng[k]:.2g} deg < {min_range_deg:g})")
        report.append(f"{DOF_NAMES[k]}: not fitted ({why}); kept from the base model")
    if not captured.any():
        raise HandRigError("no DOF moves in the captures: nothing to fit (every column is "
                           "missing or constant)", where="captures")
    d = int(captured.sum())
    n = allx.shape[0]
    if n < d + 1:
        raise HandRigError(f"{n} frames for {d} captured DOFs: a fit needs at least {d + 1} "
                           "frames (more frames, or --method paper, which fits pairs)",
                           where="captures")
    for r in recs:
        r.angles_deg[:, ~captured] = np.nan
    return Cleaned(recs, captured, report, dropped)
