"""``python -m hand_rig demo``: the paper's experiment on the built-in model.

Only the thumb and the middle finger are given (Fig. 16); the equilibrium sets the
other fingers. Prints the solved postures, and writes them as JSON to ``--out``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core import DOF_NAMES, PostureModel, Skeleton, keypoints
from ..core.jsonio import write_json

HELP = "Run the paper's experiment: key thumb and middle finger, solve the rest, print it."

#: Keyed DOFs of the paper's Fig. 16: thumb and middle finger, closing over the sequence.
KEYED = ("thumb.tm.flex", "thumb.tm.abd", "thumb.mcp.flex", "thumb.ip.flex",
         "middle.mcp.flex", "middle.pip.flex", "middle.dip.flex")
_CLOSED = np.array([35.0, 45.0, 30.0, 40.0, 80.0, 95.0, 60.0])


def sequence(frames=5):
    """Pins of the demo sequence: thumb and middle finger from rest to closed.

    Parameters
    ----------
    frames : int
        Number of frames (>= 2).

    Returns
    -------
    list of dict
        Per frame, DOF -> pinned angle in degrees.
    """
    return [dict(zip(KEYED, (_CLOSED * t).tolist())) for t in np.linspace(0.0, 1.0, frames)]


def add_arguments(parser):
    """Add this command's options.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="also write the solved sequence to DIR/demo_postures.json")
    parser.add_argument("--frames", type=int, default=5, help="frames in the sequence")


def run(args):
    """Run the command.

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    int
    """
    from ..core.errors import HandRigError

    if args.frames < 2:
        raise HandRigError(f"must be >= 2; got {args.frames}", where="--frames")
    model = PostureModel.default()
    skel = Skeleton.default()
    rows = []
    print("frame  " + "  ".join(f"{d:>7s}" for d in ("thumb", "index", "middle", "ring",
                                                      "little")) + "   J (MCP/PIP/DIP flexion)")
    for f, pins in enumerate(sequence(args.frames)):
        res = model.solve(pins=pins)
        a = res.angles_deg
        cols = []
        for d in ("thumb", "index", "middle", "ring", "little"):
            j = ("tm", "mcp", "ip") if d == "thumb" else ("mcp", "pip", "dip")
            cols.append("/".join(f"{a[f'{d}.{x}.flex']:.0f}" for x in j))
        print(f"{f:5d}  " + "  ".join(f"{c:>7s}" for c in cols) + f"   {res.energy:.1f}")
        kp = keypoints(skel, res.angles)
        rows.append({"frame": f, "pinned": sorted(pins), "angles_deg": a,
                     "energy": res.energy, "keypoints_m": kp.round(6).tolist()})
    print("Pinned (keyed): " + ", ".join(KEYED) + "; every other DOF follows the equilibrium.")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "demo_postures.json", {"dof_names": list(DOF_NAMES), "frames": rows})
        print(f"Wrote {out / 'demo_postures.json'}")
    return 0
