#!/usr/bin/env python3
"""Choose the dataset sampler's posture defaults from the bundled real captures.

The sampler (``hand_rig.core.dataset.sampler``) draws a target posture around the default
model's natural posture with a grip level ``g ~ U(grip)`` and per-DOF spreads, and pins
``U{pins}`` DOFs. This script grid-searches ``grip``, ``flex_sigma_deg`` and ``pins`` for
the postures whose distribution is closest to the Leap Motion recordings in
``samples/capture/leap`` (:func:`hand_rig.core.evaluate.distribution.posture_distance`:
closure plus per-DOF 1-Wasserstein distance, each recording weighted equally), prints the
table, and with ``--validate DIR ...`` the same distances to captures of other devices
(held out: not used for the choice). docs/pipelines.md has the result.

Usage::

    .venv/blender-5.3/bin/python scripts/fit_sampler_posture.py [--validate DIR ...]
    .venv/blender-5.3/bin/python scripts/fit_sampler_posture.py --check
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hand_rig.core.capture import read_capture  # noqa: E402
from hand_rig.core.dataset.config import DEFAULTS, parse_config  # noqa: E402
from hand_rig.core.dataset.sampler import Sampler  # noqa: E402
from hand_rig.core.evaluate.distribution import posture_distance  # noqa: E402
from hand_rig.core.model import PostureModel  # noqa: E402

#: The grid (grip ranges with lo <= hi).
GRIP_LO = (-0.3, -0.15, 0.0)
GRIP_HI = (0.0, 0.25, 0.5, 1.0)
FLEX_SIGMA = (10.0, 15.0, 20.0)
PINS = ((0, 0), (0, 3))
#: Postures drawn per candidate (seed 11, without contact: the distribution is the
#: equilibrium's; contact moves the few overlapping postures by millimetres).
N_DRAWS = 600


def sampled(posture, model, n=N_DRAWS, seed=11):
    """Postures of the sampler with these posture settings, ``(n, 25)`` degrees."""
    cfg = parse_config({"posture": {**posture, "avoid_contact": False}})
    s = Sampler(cfg, model)
    return np.array([s.draw(seed, i).pose[6:] for i in range(n)])


def recordings(folder):
    """Every joint-angle CSV of a folder, one array each."""
    return [read_capture(p).angles_deg for p in sorted(Path(folder).glob("*.csv"))]


def search(model, train, validate=(), report=print):
    """Score every grid point; returns ``(best posture settings, rows)``."""
    rows = []
    for lo, hi, sigma, pins in itertools.product(GRIP_LO, GRIP_HI, FLEX_SIGMA, PINS):
        if hi < lo:
            continue
        posture = {"grip": [lo, hi], "flex_sigma_deg": sigma, "pins": list(pins)}
        x = sampled(posture, model)
        d = posture_distance(x, train)
        held = [posture_distance(x, v) for v in validate]
        rows.append((d["closure_deg"] + d["per_dof_deg"], posture, d, held))
        report(_row(posture, d, held))
    return min(rows, key=lambda r: r[0])[1], rows


def _row(posture, d, held):
    cells = [f"[{posture['grip'][0]:g}, {posture['grip'][1]:g}]",
             f"{posture['flex_sigma_deg']:g}", f"{posture['pins']}",
             f"{d['closure_deg']:.1f} / {d['per_dof_deg']:.1f}"]
    cells += [f"{h['closure_deg']:.1f} / {h['per_dof_deg']:.1f}" for h in held]
    return "| " + " | ".join(cells) + " |"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--validate", nargs="+", default=[], metavar="DIR",
                    help="folders of joint-angle CSVs of other devices (scored, not used)")
    ap.add_argument("--check", action="store_true",
                    help="exit 1 unless the shipped defaults are the grid's best")
    args = ap.parse_args()
    model = PostureModel.default()
    train = recordings(ROOT / "samples/capture/leap")
    validate = [recordings(v) for v in args.validate]
    head = ["grip", "flex_sigma_deg", "pins", "bundled Leap: closure / per-DOF W1 (deg)"]
    head += [f"{Path(v).name} (held out)" for v in args.validate]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    best, _ = search(model, train, validate)
    shipped = {k: DEFAULTS["posture"][k] for k in ("grip", "flex_sigma_deg", "pins")}
    print(f"best: {best}; shipped defaults: {shipped}")
    if args.check:
        same = (np.allclose(best["grip"], shipped["grip"])
                and best["flex_sigma_deg"] == shipped["flex_sigma_deg"]
                and list(best["pins"]) == list(shipped["pins"]))
        print("shipped posture defaults are the grid's best" if same else
              "shipped posture defaults differ from the grid's best")
        return 0 if same else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
