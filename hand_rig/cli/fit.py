"""``python -m hand_rig fit``: natural-posture rules fitted from captured motion."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from ..core.errors import HandRigError

log = logging.getLogger(__name__)

HELP = ("Fit the posture model to captured motion (CSV, markers, BVH): by default the "
        "Gaussian of natural postures (rest angles, stiffness, couplings).")


def add_capture_arguments(parser):
    """Options shared by ``fit`` and ``evaluate`` for reading captures.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    parser.add_argument("--unit", choices=("deg", "rad", "auto"), default="deg",
                        help="unit of joint-angle CSVs (default deg: radians are refused "
                             "with a message; auto converts them with a warning)")
    parser.add_argument("--side", choices=("R", "L"), default=None,
                        help="hand side of marker/BVH captures (default: R for markers, "
                             "detected from the names for BVH)")
    parser.add_argument("--skeleton", metavar="S.json",
                        help="rest skeleton the 3-D marker/BVH angles are measured against "
                             "(default: the default skeleton)")
    parser.add_argument("--bvh-map", metavar="MAP.json",
                        help="BVH joint names per hand_rig link (see docs/fitting.md)")


def check_out_path(path, option="--out"):
    """Refuse an output file whose folder does not exist, before any work is done.

    Parameters
    ----------
    path : str
        The output file.
    option : str
        Option name for the message.
    """
    parent = Path(path).expanduser().resolve().parent
    if not parent.is_dir():
        raise HandRigError(f"folder {str(parent)!r} does not exist (nothing written)",
                           where=option)


def capture_devices(paths, mode):
    """Calibration group of each capture file, per ``--devices``.

    Parameters
    ----------
    paths : list of str
        The files.
    mode : {"one", "folder"}
        One group for all, or one per parent folder.

    Returns
    -------
    list of str or None
    """
    if mode == "one":
        return None
    return [str(Path(p).resolve().parent) for p in paths]


def add_derived_argument(parser):
    """``--derived``: what a fit does with a column a device derived from another.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    parser.add_argument("--derived", choices=("keep", "drop"), default="keep",
                        help="a column the device derives from another (Leap: DIP = PIP): "
                             "fit it as recorded (keep, default: a model of this device's "
                             "output) or leave it out and keep the base model's coupling "
                             "(drop: for a model meant for other devices, as the shipped "
                             "default)")


def load_captures(paths, args):
    """Read every capture named on the command line.

    Parameters
    ----------
    paths : list of str
        Capture files: joint-angle CSV, marker CSV, BVH (needs bpy).
    args : argparse.Namespace
        Options of :func:`add_capture_arguments`.

    Returns
    -------
    list of hand_rig.core.capture.Capture
    """
    from ..core.capture import read_capture
    from ..core.skeleton import Skeleton

    skel = Skeleton.from_json(args.skeleton) if args.skeleton else None
    caps = []
    for p in paths:
        if Path(p).suffix.lower() == ".bvh":
            try:
                import bpy  # noqa: F401  (Blender's BVH importer)

                from ..blender.bvh_capture import read_bvh
            except ImportError:
                raise HandRigError("BVH input needs Blender's Python (bpy): run "
                                   "e.g. .venv/blender-5.3/bin/python -m hand_rig fit ...",
                                   where=p) from None
            caps.append(read_bvh(p, side=args.side, map_path=args.bvh_map, skeleton=skel))
        else:
            caps.append(read_capture(p, unit=args.unit, skeleton=skel, side=args.side or "R"))
        c = caps[-1]
        log.info("%s: %d frames, %d DOFs", p, c.n_frames, int(c.present.sum()))
    return caps


def rule_set(spec, base, captures, max_pairs=12, min_r=0.8):
    """The rule set named by ``--rules``.

    Parameters
    ----------
    spec : str
        ``default`` (SPEC §2 rules), ``base`` (the rules of ``--base``), ``propose``
        (strongest correlations in the data) or a JSON file (``{"pairs": ...}`` or a
        model).
    base : PostureModel
        The base model.
    captures : list of Capture
        The data (for ``propose``).
    max_pairs : int
        At most this many proposed pairs.
    min_r : float
        Smallest |r| of a proposed pair.

    Returns
    -------
    list of Constraint
    """
    from ..core.capture import pool
    from ..core.fit import propose_pairs, read_rule_set, rules_from_model, rules_from_pairs
    from ..core.jsonio import read_json
    from ..core.model import PostureModel

    if spec == "default":
        return rules_from_model(PostureModel.anatomical())
    if spec == "base":
        return rules_from_model(base)
    if spec == "propose":
        pairs = propose_pairs(pool(captures), max_pairs=max_pairs, min_abs_r=min_r)
        if not pairs:
            raise HandRigError(f"no DOF pair correlates with |r| >= {min_r:g}", where="--rules")
        return rules_from_pairs(pairs)
    return read_rule_set(read_json(spec), where=spec)


def add_arguments(parser):
    """Add this command's options.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    from ..core.fit import METHODS

    parser.add_argument("captures", nargs="+", metavar="CAPTURE",
                        help="joint-angle CSV, marker CSV (.x/.y[/.z] columns) or BVH files; "
                             "one recording each")
    parser.add_argument("--method", choices=METHODS, default="gaussian",
                        help="gaussian (default): the Gaussian of natural postures, shrinkage "
                             "chosen by leave-one-recording-out cross-validation; sparse: the "
                             "same as readable pair rules on a tree of couplings; paper: the "
                             "paper's pairwise line fits (Eq. 16 weights)")
    parser.add_argument("--rules", default=None, metavar="default|base|propose|R.json",
                        help="paper: the rule set (SPEC defaults [default], the --base model's "
                             "rules, pairs proposed from the data, or a JSON file {\"pairs\": "
                             "[[DOF, DOF], ...]})")
    parser.add_argument("--pairs", choices=("chow-liu", "anatomical"), default="chow-liu",
                        help="sparse: the tree of couplings: the Chow-Liu tree of the data "
                             "(default) or the base model's anatomical pairs")
    parser.add_argument("--devices", choices=("one", "folder"), default="one",
                        help="calibration groups: one device for all files (default), or one "
                             "per folder (offsets between folders are removed)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the cross-validation's random pin sets (default 0)")
    add_derived_argument(parser)
    parser.add_argument("--max-pairs", type=int, default=12,
                        help="paper with --rules propose: at most this many pairs (default 12)")
    parser.add_argument("--min-r", type=float, default=None,
                        help="paper with --rules propose, or sparse: smallest |correlation| of "
                             "a pair (default 0.8 for paper, 0 for sparse)")
    parser.add_argument("--weighting", choices=("precision", "paper", "uniform"),
                        default="precision",
                        help="paper: rule weights: precision (default; tight rules stiff), "
                             "paper (Eq. 16 as printed), uniform")
    parser.add_argument("--tolerance", type=float, default=None, metavar="DEG",
                        help="paper, precision weighting: weight = (DEG / rms)^2 (default 20)")
    parser.add_argument("--base", metavar="M.json",
                        help="model giving the limits, the springs and rules of DOFs the "
                             "captures lack, and the prior (default: the anatomical model)")
    parser.add_argument("--out", required=True, metavar="M.json", help="fitted model file")
    parser.add_argument("--report", metavar="DIR",
                        help="write summary tables and pictures (needs matplotlib): Fig. 7-style "
                             "scatters (paper) or couplings and cross-validation (gaussian)")
    parser.add_argument("--no-pictures", action="store_true",
                        help="with --report: tables only")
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
    from ..core.capture import pool
    from ..core.fit import TOLERANCE_DEG, fit_model
    from ..core.model import PostureModel
    from ._report import fit_table, write_fit_report

    check_out_path(args.out)
    if args.report and not args.no_pictures:
        from ._report import _pyplot

        _pyplot()  # fail before any work if the pictures cannot be drawn
    if args.method != "paper" and args.rules is not None:
        raise HandRigError(f"--rules applies to --method paper (method {args.method} fits "
                           "every coupling; sparse chooses its pairs with --pairs)",
                           where="--rules")
    base = PostureModel.from_json(args.base) if args.base else PostureModel.anatomical()
    caps = load_captures(args.captures, args)
    say = lambda m: print(m, file=sys.stderr)  # noqa: E731
    if args.method == "paper":
        min_r = 0.8 if args.min_r is None else args.min_r
        rules = rule_set(args.rules or "default", base, caps, args.max_pairs, min_r)
        res = fit_model(caps, method="paper", rules=rules, base=base, weighting=args.weighting,
                        tolerance_deg=args.tolerance or TOLERANCE_DEG, report=say)
    else:
        res = fit_model(caps, method=args.method, base=base,
                        pairs=args.pairs,
                        min_abs_r=args.min_r or 0.0,
                        devices=capture_devices(args.captures, args.devices), seed=args.seed,
                        derived=args.derived, report=say)
    res.model.to_json(args.out)
    print(fit_table(res))
    print(f"wrote {args.out}")
    if args.report:
        files = write_fit_report(res, pool(caps), args.report, pictures=not args.no_pictures)
        print(f"wrote {len(files)} report files to {args.report}")
    return 0
