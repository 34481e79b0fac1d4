"""``python -m hand_rig evaluate``: held-out prediction error of a model vs baselines."""

from __future__ import annotations

import json
import sys

HELP = ("Pin some DOFs of captured frames, predict the rest; RMS / 95th-percentile error "
        "vs rest, mean and linear-regression baselines, cross-validated.")


def add_arguments(parser):
    """Add this command's options.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    from ..core.evaluate import PIN_PRESETS
    from .fit import add_capture_arguments

    parser.add_argument("model", metavar="MODEL.json",
                        help="the model (with --cv: its rules are refitted per fold, its "
                             "stiffness and limits kept); 'default' for the built-in one")
    parser.add_argument("captures", nargs="+", metavar="CAPTURE", help="capture files")
    parser.add_argument("--pins", default="paper",
                        help=f"pin preset ({', '.join(PIN_PRESETS)}) or comma-separated DOFs "
                             "(default paper: thumb and middle finger)")
    parser.add_argument("--cv", choices=("auto", "file", "cycle", "block", "none"),
                        default="auto",
                        help="cross-validation: leave one file out, leave cycle k out, leave "
                             "block k of 3 out, or none (evaluate MODEL as given on CAPTURE; "
                             "baselines from --train); auto: file if several files, else "
                             "cycle, else block")
    parser.add_argument("--train", nargs="+", metavar="CAPTURE", default=None,
                        help="with --cv none: training captures for the mean and linear "
                             "baselines (default: the evaluated captures themselves)")
    parser.add_argument("--weighting", choices=("precision", "paper", "uniform"),
                        default="precision", help="rule weights when refitting per fold")
    parser.add_argument("--json", action="store_true", help="print the full result as JSON")
    parser.add_argument("--report", metavar="DIR",
                        help="write evaluation.md/.json and a bar chart (needs matplotlib)")
    parser.add_argument("--no-pictures", action="store_true", help="with --report: tables only")
    add_capture_arguments(parser)


def run(args):
    """Run the command.

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    int
    """
    import numpy as np

    from ..core.evaluate import cross_validate, evaluate, format_table
    from ..core.fit import rules_from_model
    from ..core.model import PostureModel
    from ._report import write_eval_report
    from .fit import load_captures

    if args.report and not args.no_pictures:
        from ._report import _pyplot

        _pyplot()  # fail before any work if the pictures cannot be drawn
    model = PostureModel.default() if args.model == "default" else \
        PostureModel.from_json(args.model)
    caps = load_captures(args.captures, args)
    if args.cv == "none":
        train = load_captures(args.train, args) if args.train else caps
        res = evaluate(model, np.concatenate([c.angles_deg for c in caps]),
                       np.concatenate([c.angles_deg for c in train]), pins=args.pins)
        res["cv"] = "none"
    else:
        res = cross_validate(caps, pins=args.pins, cv=args.cv, rules=rules_from_model(model),
                             base=model, weighting=args.weighting,
                             report=lambda m: print(m, file=sys.stderr))
    res["preset"] = args.pins
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"pins: {args.pins} ({len(res['pins'])} DOFs); cv: {res['cv']}; "
              f"{res['frames']} frames")
        print(format_table(res))
    if args.report:
        files = write_eval_report(res, args.report, pictures=not args.no_pictures)
        print(f"wrote {len(files)} report files to {args.report}")
    return 0
