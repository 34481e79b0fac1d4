"""``python -m hand_rig evaluate``: held-out prediction error of a model vs baselines."""

from __future__ import annotations

import json
import sys

from ..core.errors import HandRigError

HELP = ("Leave one recording out: fit on the others, pin some DOFs of the held-out frames, "
        "predict the rest; RMS error vs per-pin-set linear regression, a PCA prior, the "
        "training mean and rest, at the paper's pins and over random pin sets.")


def add_arguments(parser):
    """Add this command's options.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    from ..core.evaluate import PCA_K, PIN_PRESETS, SCORES
    from ..core.fit import METHODS
    from .fit import add_capture_arguments, add_derived_argument

    parser.add_argument("captures", nargs="+", metavar="CAPTURE",
                        help="capture files, one recording each")
    parser.add_argument("--method", choices=METHODS, default="gaussian",
                        help="fit method refitted on the training recordings of every fold "
                             "(default gaussian, what `fit` does by default)")
    parser.add_argument("--model", metavar="M.json|default|anatomical", default=None,
                        help="evaluate this model as it is in every fold instead of refitting "
                             "(e.g. the shipped default on another device's recordings)")
    parser.add_argument("--base", metavar="M.json",
                        help="base model of the fits (default: the anatomical model)")
    parser.add_argument("--pins", default="paper",
                        help=f"primary pin preset ({', '.join(PIN_PRESETS)}) or comma-separated "
                             "DOFs (default paper: the thumb's and middle finger's DOFs the "
                             "captures have)")
    parser.add_argument("--pin-sets", type=int, default=30, metavar="N",
                        help="also score N seeded random pin sets of 1-6 captured flexions "
                             "(default 30; 0 for none)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random pin sets")
    parser.add_argument("--pca-k", type=int, default=PCA_K,
                        help=f"principal components of the PCA prior (default {PCA_K})")
    parser.add_argument("--score", choices=SCORES, default="flexion",
                        help="score the free flexions (default) or every free DOF")
    parser.add_argument("--cv", choices=("auto", "file", "cycle", "block", "none"),
                        default="auto",
                        help="cross-validation: leave one file out, leave cycle k out, leave "
                             "block k of 3 out, or none (evaluate --model on CAPTURE; "
                             "baselines from --train); auto: file if several files, else "
                             "cycle, else block")
    parser.add_argument("--train", nargs="+", metavar="CAPTURE", default=None,
                        help="with --cv none: training captures for the baselines (default: "
                             "the evaluated captures themselves)")
    parser.add_argument("--json", action="store_true", help="print the full result as JSON")
    parser.add_argument("--report", metavar="DIR",
                        help="write evaluation.md/.json and a figure (needs matplotlib)")
    parser.add_argument("--no-pictures", action="store_true", help="with --report: tables only")
    parser.add_argument("--measured-only", action="store_true",
                        help="neither pin nor score the columns a device derived from "
                             "another (e.g. Leap's DIP = PIP), as the fit leaves them out; "
                             "by default every captured cell is scored as recorded")
    add_derived_argument(parser)
    add_capture_arguments(parser)


def _model(spec):
    from ..core.model import PostureModel

    if spec == "default":
        return PostureModel.default()
    if spec == "anatomical":
        return PostureModel.anatomical()
    return PostureModel.from_json(spec)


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
    from ..core.model import PostureModel
    from ._report import write_eval_report
    from .fit import load_captures

    if args.report and not args.no_pictures:
        from ._report import _pyplot

        _pyplot()  # fail before any work if the pictures cannot be drawn
    if args.cv == "none" and args.model is None:
        raise HandRigError("--cv none evaluates a given model: add --model M.json (or "
                           "default)", where="--cv")
    model = None if args.model is None else _model(args.model)
    base = PostureModel.from_json(args.base) if args.base else None
    caps = load_captures(args.captures, args)
    own_train = bool(args.train) and args.cv == "none"
    train = load_captures(args.train, args) if own_train else None
    if args.measured_only:
        from ..core.fit.clean import blank_derived

        caps, lines = blank_derived(caps)
        if own_train:
            train, more = blank_derived(train)
            lines += more
        for line in lines:
            print(line, file=sys.stderr)
    opts = dict(pins=args.pins, pin_sets=args.pin_sets, seed=args.seed, pca_k=args.pca_k,
                score=args.score)
    if args.cv == "none":
        res = evaluate(model, np.concatenate([c.angles_deg for c in caps]),
                       np.concatenate([c.angles_deg for c in (train or caps)]), **opts)
        res["cv"] = "none"
        res["method"] = "given model"
    else:
        res = cross_validate(caps, cv=args.cv, method=args.method, model=model, base=base,
                             report=lambda m: print(m, file=sys.stderr),
                             derived=args.derived, **opts)
    res["preset"] = args.pins
    if args.json:
        print(json.dumps(res, indent=2, allow_nan=False))
    else:
        print(f"pins: {args.pins} ({len(res['pins'])} DOFs); cv: {res['cv']}; "
              f"{res['frames']} frames; scored: free {args.score}")
        print(format_table(res))
    if args.report:
        files = write_eval_report(res, args.report, pictures=not args.no_pictures)
        print(f"wrote {len(files)} report files to {args.report}")
    return 0
