"""``python -m hand_rig fit``: natural-posture rules fitted from captured motion."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from ..core.errors import HandRigError

log = logging.getLogger(__name__)

HELP = "Fit the natural-posture rules of a model to captured motion (CSV, markers, BVH)."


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
        return rules_from_model(PostureModel.default())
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
    parser.add_argument("captures", nargs="+", metavar="CAPTURE",
                        help="joint-angle CSV, marker CSV (.x/.y[/.z] columns) or BVH files; "
                             "pooled")
    parser.add_argument("--rules", default="default", metavar="default|base|propose|R.json",
                        help="rule set: SPEC defaults, the --base model's rules, pairs proposed "
                             "from the data, or a JSON file {\"pairs\": [[DOF, DOF], ...]}")
    parser.add_argument("--max-pairs", type=int, default=12,
                        help="with --rules propose: at most this many pairs (default 12)")
    parser.add_argument("--min-r", type=float, default=0.8,
                        help="with --rules propose: smallest |correlation| (default 0.8)")
    parser.add_argument("--weighting", choices=("precision", "paper", "uniform"),
                        default="precision",
                        help="rule weights: precision (default; tight rules stiff), paper "
                             "(Eq. 16 as printed), uniform")
    parser.add_argument("--tolerance", type=float, default=None, metavar="DEG",
                        help="precision weighting: weight = (DEG / rms)^2 (default 20)")
    parser.add_argument("--base", metavar="M.json",
                        help="model giving stiffness and limits (default: built-in)")
    parser.add_argument("--out", required=True, metavar="M.json", help="fitted model file")
    parser.add_argument("--report", metavar="DIR",
                        help="write Fig. 7-style pictures (needs matplotlib) and summary tables")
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

    if args.report and not args.no_pictures:
        from ._report import _pyplot

        _pyplot()  # fail before any work if the pictures cannot be drawn
    base = PostureModel.from_json(args.base) if args.base else PostureModel.default()
    caps = load_captures(args.captures, args)
    rules = rule_set(args.rules, base, caps, args.max_pairs, args.min_r)
    res = fit_model(caps, rules=rules, base=base, weighting=args.weighting,
                    tolerance_deg=args.tolerance or TOLERANCE_DEG,
                    report=lambda m: print(m, file=sys.stderr))
    res.model.to_json(args.out)
    print(fit_table(res))
    print(f"wrote {args.out}")
    if args.report:
        files = write_fit_report(res, pool(caps), args.report, pictures=not args.no_pictures)
        print(f"wrote {len(files)} report files to {args.report}")
    return 0
