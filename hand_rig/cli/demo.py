"""``python -m hand_rig demo``: the paper's experiment, solved and rendered headless.

Only the thumb and the middle finger are keyed (Fig. 16); the equilibrium sets every
other finger. The command prints the solved sequence, writes it to
``OUT/demo_postures.json`` and renders it with the bpy module: ``OUT/frames/``,
``OUT/contact_sheet.png`` and ``OUT/demo.mp4``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..core import DOF_NAMES, KEYPOINT_NAMES, PostureModel
from ..core.dataset.sequence import parse_sequence
from ..core.errors import HandRigError
from ..core.fk import keypoints
from ..core.jsonio import read_json, write_json

HELP = "Run the paper's experiment: key thumb and middle finger, solve the rest, render it."

_DIGITS = ("thumb", "index", "middle", "ring", "little")


def add_arguments(parser):
    """Add this command's options.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    parser.add_argument("--out", default="out", metavar="DIR",
                        help="output directory (default: out)")
    parser.add_argument("--frames", type=int, default=24,
                        help="frames in the sequence (>= 3, default 24)")
    parser.add_argument("--resolution", type=int, default=320, help="image size in pixels")
    parser.add_argument("--engine", default="WORKBENCH",
                        help="WORKBENCH (default), CYCLES or EEVEE")
    parser.add_argument("--no-video", action="store_true", help="skip the FFmpeg video")
    parser.add_argument("--no-render", action="store_true",
                        help="only solve and print (no Blender needed)")


def _summary(angles):
    cols = []
    for d in _DIGITS:
        joints = ("tm", "mcp", "ip") if d == "thumb" else ("mcp", "pip", "dip")
        cols.append("/".join(f"{angles[DOF_NAMES.index(f'{d}.{j}.flex')]:.0f}"
                             for j in joints))
    return "  ".join(f"{c:>9s}" for c in cols)


def run(args):
    """Run the command.

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    int
    """
    from ..render.demo import fig16_document

    doc = fig16_document(args.frames, args.resolution, args.engine)
    seq = parse_sequence(doc)
    model = PostureModel.default()
    poses, warnings = seq.solve(model)
    skeleton = seq.skeleton()
    print("Paper Fig. 16: keyed " + ", ".join(sorted(seq.pins)) + "; the rest follows.")
    print("frame  " + "  ".join(f"{d:>9s}" for d in _DIGITS) + "   (flexion, deg)")
    rows = []
    for f, pose in zip(seq.frames, poses):
        angles = pose[6:]
        print(f"{int(f):5d}  {_summary(angles)}")
        rows.append({"frame": int(f), "angles_deg": dict(zip(DOF_NAMES, angles.tolist())),
                     "energy": float(model.energy(angles)),
                     "keypoints_m": keypoints(skeleton, pose).round(6).tolist()})
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HandRigError(f"cannot create output directory: {exc.strerror}",
                           where=str(out)) from None
    doc = {"dof_names": list(DOF_NAMES), "keypoint_names": list(KEYPOINT_NAMES),
           "keypoints_space": "model frame of the default skeleton (not rendered)",
           "pinned": sorted(seq.pins), "frames": rows}
    write_json(out / "demo_postures.json", doc)
    print(f"wrote {out / 'demo_postures.json'}")
    if args.no_render:
        return 0
    try:
        import bpy  # noqa: F401
    except ImportError:
        raise HandRigError("rendering needs the bpy module (Blender as a Python module); "
                           "run it in .venv/blender-5.3 or pass --no-render",
                           where="demo") from None
    from ..render.demo import run_demo

    t0 = time.perf_counter()
    res = run_demo(out, frames=args.frames, resolution=args.resolution, engine=args.engine,
                   video=not args.no_video, progress_stream=sys.stderr)
    # The rendered hand is the sample scans' hand: its keypoints come from the frames'
    # annotations, so the summary matches the pictures.
    for row, png in zip(rows, res["frames"]):
        ann = read_json(Path(png).with_suffix(".json"))
        row["keypoints_m"] = ann["keypoints_world_m"]
    doc["keypoints_space"] = "world frame of the rendered hand (as in the annotations)"
    write_json(out / "demo_postures.json", doc)
    print(f"rendered {len(res['frames'])} frames to {out / 'frames'}")
    print(f"contact sheet: {res['contact_sheet']}")
    if res.get("video"):
        print(f"video: {res['video']}")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0
