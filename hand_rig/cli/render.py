"""``python -m hand_rig render``: render a posture sequence headless (bpy module)."""

from __future__ import annotations

import sys

HELP = "Solve and render a posture sequence (JSON) headless: images, annotations, passes."


def add_arguments(parser):
    """Add this command's options.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    parser.add_argument("sequence", metavar="SEQUENCE.json", help="posture sequence file")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--blend", metavar="FILE",
                        help="render the hand_rig armature of this .blend (default: the "
                             "sample hand)")


def run(args):
    """Run the command.

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    int
    """
    from pathlib import Path

    from ..core.dataset.sequence import load_sequence
    from ..core.errors import HandRigError

    seq = load_sequence(args.sequence)  # every check before Blender starts
    if args.blend is not None and not Path(args.blend).is_file():
        raise HandRigError("no such .blend file", where=args.blend)
    from ..render.sequence import render_sequence

    res = render_sequence(seq, args.out, blend=args.blend, progress_stream=sys.stderr)
    print(f"render: {len(res['stems'])} images of {len(res['frames'])} frames in {args.out}")
    for w in res["warnings"]:
        print(f"warning: {w}")
    return 0
