#!/usr/bin/env python3
"""Fit the shipped default posture model from the bundled real captures.

Runs ``hand_rig.core.fit.fit_model`` (the default method, on the anatomical model, with the
device's derived columns left out) on the Leap Motion recordings in
``samples/capture/leap`` and writes ``hand_rig/core/data/default_model.json``.
``tests/core/test_fit_gaussian.py`` checks that running this again reproduces the shipped
file (all but the date and version).

Usage::

    .venv/blender-5.3/bin/python scripts/fit_default_model.py [--check]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hand_rig.core.capture import read_capture  # noqa: E402
from hand_rig.core.defaults import DEFAULT_MODEL_PATH  # noqa: E402
from hand_rig.core.fit import fit_model  # noqa: E402

#: The recordings the default is fitted from (paths relative to the repository root).
CAPTURES = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "samples/capture/leap").glob("*.csv"))


def fit_default():
    """The default model fitted from the bundled captures (a FitResult)."""
    import os

    cwd = os.getcwd()
    os.chdir(ROOT)  # provenance names the files relative to the repository
    try:
        caps = [read_capture(p) for p in CAPTURES]
        # Leap's derived columns (every DIP = its PIP, the thumb's IP = its MCP) are its
        # hand model's rule, not the hand's: a default for every device leaves them out.
        res = fit_model(caps, method="gaussian", derived="drop")
    finally:
        os.chdir(cwd)
    res.model.provenance["fitted_by"] = "scripts/fit_default_model.py"
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="only compare a fresh fit with the shipped file; exit 1 if they differ")
    args = ap.parse_args()
    res = fit_default()
    doc = res.model.to_dict()
    if args.check:
        shipped = json.loads(DEFAULT_MODEL_PATH.read_text())
        for d in (doc, shipped):
            d["provenance"].pop("date", None)
            d["provenance"].pop("hand_rig_version", None)
        same = json.dumps(doc, sort_keys=True) == json.dumps(shipped, sort_keys=True)
        print("shipped default model is up to date" if same else "shipped default model differs")
        return 0 if same else 1
    DEFAULT_MODEL_PATH.parent.mkdir(parents=True, exist_ok=True)
    res.model.to_json(DEFAULT_MODEL_PATH)
    print(f"wrote {DEFAULT_MODEL_PATH.relative_to(ROOT)}: {len(res.model.constraints)} rules, "
          f"lam {res.details['lam']:g}, nu {res.details['nu']}, {res.n_frames} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
