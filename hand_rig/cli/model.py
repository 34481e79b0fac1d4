"""``python -m hand_rig model``: print the default model or validate a model file."""

from __future__ import annotations

import json

from ..core import PostureModel

HELP = "Print the default posture model JSON, or validate a model file."


def add_arguments(parser):
    """Add this command's options.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    sub = parser.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    sub.add_parser("default", help="print the default model JSON",
                   description="Print the default model JSON (SPEC §2 format).")
    v = sub.add_parser("validate", help="check a model file; exit 2 with a message if bad",
                       description="Check a model file; exit 2 with a one-line message if bad.")
    v.add_argument("path", metavar="M.json")


def run(args):
    """Run the command.

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    int
    """
    if args.action == "default":
        print(json.dumps(PostureModel.default().to_dict(), indent=2))
        return 0
    model = PostureModel.from_json(args.path)
    print(f"{args.path}: valid hand_rig model: {len(model.dof_names)} DOFs, "
          f"{len(model.constraints)} rules")
    return 0
