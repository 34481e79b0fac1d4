"""Synthetic capture sequences from known rules plus realistic noise.

The samples under ``samples/capture/`` are made by :func:`write_samples` (command:
``python -m hand_rig.core.capture_gen samples/capture``); they exist so that the
fitting can be checked against rules that are known exactly (:data:`TRUE_RULES`).

How a sequence is made (all angles in degrees):

1. **Cycles.** Each motion is a number of flex/extension cycles; every cycle has
   10-30 frames (like the paper's Fig. 7) and an amplitude drawn from 85-100 % of
   the motion's range; the closing parameter ``s`` runs ``0 -> 1 -> 0`` as
   ``(1 - cos)/2``.
2. **Drivers.** Per motion (:data:`MOTIONS`), a few driving DOFs move linearly with
   ``s`` between a start and an end angle: the middle MCP (the others follow it),
   the index MCP (individuated: it does not follow the middle finger in "point"
   and "pinch"), the thumb, and the abductions (in "spread").
3. **Rules.** The dependent DOFs follow :data:`TRUE_RULES` exactly (PIP from MCP,
   DIP from PIP, thumb IP from thumb MCP, ring/little MCP from their radial
   neighbour, hm from MCP), each with a small *rule violation* (Gaussian,
   0.6 deg): a hand never follows a rule perfectly.
4. **Measurement noise.** Every captured angle gets independent Gaussian noise of
   1.2 deg (the same on all DOFs, as for angles measured from markers of similar
   accuracy), and about 1 % of the cells are lost (written empty, like a marker
   that dropped out).

Marker files are the same motion put through forward kinematics of the default
skeleton (``Skeleton.default``, metres) with 0.3 mm Gaussian jitter per marker;
the 2-D file is the radial side view of that (the model's Y and Z). The BVH file
is a BVH text of the same motion (joint rotations in the BVH convention, names of
Mixamo style, see :mod:`hand_rig.core.bvh`).
"""

from __future__ import annotations

import argparse
import csv
import io
import logging
import math
from pathlib import Path

import numpy as np

from .errors import HandRigError
from .skeleton import DOF_NAMES, POINT_NAMES, Skeleton

log = logging.getLogger(__name__)

_IDX = {n: i for i, n in enumerate(DOF_NAMES)}
FINGERS = ("index", "middle", "ring", "little")

#: The known rules, ``dependent = slope * driver + intercept`` (degrees), applied in
#: this order. Not the SPEC defaults, so that a fit that returns the defaults fails.
TRUE_RULES = (
    ("ring.mcp.flex", "middle.mcp.flex", 0.98, 2.0),
    ("little.mcp.flex", "ring.mcp.flex", 0.96, 3.0),
    ("index.pip.flex", "index.mcp.flex", 0.95, 2.0),
    ("middle.pip.flex", "middle.mcp.flex", 1.05, 3.0),
    ("ring.pip.flex", "ring.mcp.flex", 1.10, 3.0),
    ("little.pip.flex", "little.mcp.flex", 1.15, 4.0),
    ("index.dip.flex", "index.pip.flex", 0.72, -2.0),
    ("middle.dip.flex", "middle.pip.flex", 0.70, -2.0),
    ("ring.dip.flex", "ring.pip.flex", 0.68, -1.5),
    ("little.dip.flex", "little.pip.flex", 0.66, -1.0),
    ("thumb.ip.flex", "thumb.mcp.flex", 0.80, 2.0),
    ("ring.hm.flex", "ring.mcp.flex", 0.20, 1.0),
    ("little.hm.flex", "little.mcp.flex", 0.28, 1.0),
)

#: Motions: driving DOF -> (angle at s=0, angle at s=1). DOFs not listed hold 0.
MOTIONS = {
    "fist": {"middle.mcp.flex": (5, 85), "index.mcp.flex": (3, 82),
             "thumb.tm.flex": (10, 40), "thumb.tm.abd": (35, 20),
             "thumb.mcp.flex": (5, 45)},
    "point": {"middle.mcp.flex": (5, 85), "index.mcp.flex": (4, 10),
              "thumb.tm.flex": (10, 42), "thumb.tm.abd": (35, 15),
              "thumb.mcp.flex": (5, 40)},
    "spread": {"middle.mcp.flex": (8, -5), "index.mcp.flex": (6, -6),
               "index.mcp.abd": (0, 15), "middle.mcp.abd": (0, 3),
               "ring.mcp.abd": (0, 10), "little.mcp.abd": (0, 22),
               "thumb.tm.abd": (30, 60), "thumb.tm.flex": (8, -5),
               "thumb.mcp.flex": (6, 0)},
    "pinch": {"middle.mcp.flex": (10, 35), "index.mcp.flex": (5, 50),
              "thumb.tm.flex": (10, 35), "thumb.tm.abd": (30, 45),
              "thumb.mcp.flex": (5, 30), "thumb.mcp.abd": (0, 5)},
}

RULE_NOISE_DEG = 0.6
MEASURE_NOISE_DEG = 1.2
DROPOUT = 0.01
MARKER_JITTER_M = 0.0003


def generate(motion, n_cycles=3, seed=0, rule_noise_deg=RULE_NOISE_DEG,
             measure_noise_deg=MEASURE_NOISE_DEG, dropout=DROPOUT):
    """One synthetic capture sequence.

    Parameters
    ----------
    motion : str
        A key of :data:`MOTIONS`.
    n_cycles : int
        Flex/extension cycles.
    seed : int
        Random seed (the same seed gives the same sequence).
    rule_noise_deg, measure_noise_deg : float
        Gaussian rule violation and measurement noise (degrees).
    dropout : float
        Fraction of angle cells lost (NaN).

    Returns
    -------
    angles : numpy.ndarray
        Shape ``(N, 25)`` noisy captured angles, NaN where dropped.
    clean : numpy.ndarray
        Shape ``(N, 25)`` the angles before measurement noise (rules + violations).
    cycle : numpy.ndarray
        Shape ``(N,)`` cycle of each frame.
    """
    if motion not in MOTIONS:
        raise HandRigError(f"unknown motion {motion!r}; expected one of {', '.join(MOTIONS)}",
                           where="motion")
    rng = np.random.default_rng(seed)
    s_all, cyc = [], []
    for c in range(n_cycles):
        n = int(rng.integers(10, 31))
        amp = rng.uniform(0.85, 1.0)
        t = np.arange(n) / n
        s_all.append(amp * 0.5 * (1.0 - np.cos(2.0 * math.pi * t)))
        cyc.append(np.full(n, c))
    s = np.concatenate(s_all)
    cycle = np.concatenate(cyc)
    q = np.zeros((s.size, len(DOF_NAMES)))
    for dof, (a, b) in MOTIONS[motion].items():
        q[:, _IDX[dof]] = a + (b - a) * s
    for dep, drv, slope, icpt in TRUE_RULES:
        q[:, _IDX[dep]] = (slope * q[:, _IDX[drv]] + icpt
                           + rng.normal(0.0, rule_noise_deg, s.size))
    clean = q.copy()
    noisy = q + rng.normal(0.0, measure_noise_deg, q.shape)
    noisy[rng.random(q.shape) < dropout] = np.nan
    return noisy, clean, cycle


def _csv_text(header, rows, comment):
    buf = io.StringIO()
    for line in comment.splitlines():
        buf.write(f"# {line}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow(r)
    return buf.getvalue()


def _fmt(v, digits=3):
    return "" if not np.isfinite(v) else f"{v:.{digits}f}"


def angles_csv(angles, cycle, comment=""):
    """CSV text of a capture (``frame``, ``cycle`` and the 25 DOFs).

    Parameters
    ----------
    angles : numpy.ndarray
        Shape ``(N, 25)`` degrees.
    cycle : numpy.ndarray
        Shape ``(N,)``.
    comment : str
        Written as ``#`` lines at the top.

    Returns
    -------
    str
    """
    rows = [[i, int(cycle[i])] + [_fmt(v) for v in angles[i]] for i in range(len(angles))]
    return _csv_text(["frame", "cycle", *DOF_NAMES], rows, comment)


def markers_csv(points, cycle, comment="", dims="xyz"):
    """CSV text of marker positions (``<point>.x`` ...).

    Parameters
    ----------
    points : numpy.ndarray
        Shape ``(N, 25, len(dims))``.
    cycle : numpy.ndarray
        Shape ``(N,)``.
    comment : str
        ``#`` lines.
    dims : str
        Axis letters of the columns.

    Returns
    -------
    str
    """
    header = ["frame", "cycle"] + [f"{p}.{a}" for p in POINT_NAMES for a in dims]
    rows = [[i, int(cycle[i])] + [_fmt(v, 8) for v in points[i].ravel()]
            for i in range(len(points))]
    return _csv_text(header, rows, comment)


def marker_points(clean, seed=0, jitter_m=MARKER_JITTER_M, side="R"):
    """Marker positions of joint angles: default skeleton, metres, jittered.

    Parameters
    ----------
    clean : numpy.ndarray
        Shape ``(N, 25)`` degrees.
    seed : int
        Random seed.
    jitter_m : float
        Gaussian jitter per marker coordinate (metres).
    side : {"R", "L"}
        Hand side.

    Returns
    -------
    numpy.ndarray
        Shape ``(N, 25, 3)``.
    """
    from .fk import joint_positions

    rng = np.random.default_rng(seed)
    pts = joint_positions(Skeleton.default(side), clean)
    return pts + rng.normal(0.0, jitter_m, pts.shape)


def write_samples(out_dir, seed=2026):
    """Write the sample captures of ``samples/capture`` (see the module docstring).

    Parameters
    ----------
    out_dir : str or os.PathLike
        Output folder (created).
    seed : int
        Base seed; motion ``i`` uses ``seed + i``.

    Returns
    -------
    list of pathlib.Path
        Files written.
    """
    from .bvh import bvh_text
    from .jsonio import write_atomic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    head = ("synthetic hand capture made by hand_rig.core.capture_gen "
            "(python -m hand_rig.core.capture_gen samples/capture)")
    for i, motion in enumerate(MOTIONS):
        noisy, clean, cycle = generate(motion, n_cycles=3, seed=seed + i)
        comment = (f"{head}\nmotion {motion}, seed {seed + i}, {len(cycle)} frames in 3 cycles; "
                   f"angles in degrees")
        p = out / f"{motion}.csv"
        write_atomic(p, angles_csv(noisy, cycle, comment))
        written.append(p)
        if motion == "fist":
            pts = marker_points(clean, seed=seed + 100)
            p = out / "fist_markers.csv"
            write_atomic(p, markers_csv(pts, cycle, f"{head}\nmotion fist (seed {seed + i}), "
                                        "3-D joint-centre markers, metres, 0.3 mm jitter"))
            written.append(p)
            p = out / "fist_markers_2d.csv"
            write_atomic(p, markers_csv(pts[:, :, 1:], cycle,
                                        f"{head}\nmotion fist, radial side view (model Y, Z) "
                                        "of fist_markers.csv", dims="xy"))
            written.append(p)
        if motion == "pinch":
            p = out / "pinch.bvh"
            write_atomic(p, bvh_text(clean + np.random.default_rng(seed + 200).normal(
                0.0, 0.3, clean.shape)))
            written.append(p)
    log.info("wrote %d sample files to %s", len(written), out)
    return written


def main(argv=None):
    """Command line: ``python -m hand_rig.core.capture_gen OUT_DIR [--seed N]``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments.

    Returns
    -------
    int
    """
    ap = argparse.ArgumentParser(prog="python -m hand_rig.core.capture_gen",
                                 description="Write the synthetic sample captures.")
    ap.add_argument("out_dir")
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args(argv)
    for p in write_samples(args.out_dir, args.seed):
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
