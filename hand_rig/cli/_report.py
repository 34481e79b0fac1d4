"""Fit and evaluation reports: Fig. 7-style pictures and summary tables.

Pictures need matplotlib, an optional extra of the command line (not of the
Blender extension); it is imported only when a report is written. Tables (markdown
and JSON) need nothing.
"""

from __future__ import annotations

import io
import logging
import re
from pathlib import Path

import numpy as np

from ..core.errors import HandRigError
from ..core.jsonio import write_atomic, write_json
from ..core.skeleton import DOF_NAMES

log = logging.getLogger(__name__)
_IDX = {n: i for i, n in enumerate(DOF_NAMES)}


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise HandRigError("the picture report needs matplotlib (pip install matplotlib); "
                           "the fit itself does not", where="--report") from None
    return plt


def _slug(text):
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


def fit_table(result):
    """Markdown summary table of a fit.

    Parameters
    ----------
    result : hand_rig.core.fit.FitResult
        The fit.

    Returns
    -------
    str
    """
    lines = [f"Fitted {sum(r.fitted for r in result.rules)}/{len(result.rules)} rules on "
             f"{result.n_frames} frames, weighting `{result.weighting}`.", "",
             "| # | rule | coefficients | offset (deg) | slope | n | RMS dist (deg) | "
             "explained | weight |", "|---:|---|---|---:|---:|---:|---:|---:|---:|"]
    for i, r in enumerate(result.rules):
        coefs = ", ".join(f"{c:+.3f}" for c in r.coefficients)
        slope = "-" if r.slope is None else f"{r.slope:.3f}"
        rms = "-" if not np.isfinite(r.rms_deg) else f"{r.rms_deg:.2f}"
        expl = "-" if r.explained is None else f"{r.explained:.3f}"
        name = " ~ ".join(r.dofs) + ("" if r.fitted else " (not fitted)")
        lines.append(f"| {i} | {name} | {coefs} | {r.offset_deg:+.2f} | {slope} | {r.n} | "
                     f"{rms} | {expl} | {r.weight:.3g} |")
    if result.warnings:
        lines += ["", "Warnings:", ""] + [f"- {w}" for w in result.warnings]
    return "\n".join(lines) + "\n"


def write_fit_report(result, angles_deg, out_dir, pictures=True):
    """Write the fit report: one picture per pair rule, ``summary.md``, ``summary.json``.

    Parameters
    ----------
    result : hand_rig.core.fit.FitResult
        The fit.
    angles_deg : numpy.ndarray
        Shape ``(N, 25)``, the pooled captured angles the fit used.
    out_dir : str or os.PathLike
        Output folder (created).
    pictures : bool
        Also draw the pictures (needs matplotlib).

    Returns
    -------
    list of pathlib.Path
        Files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    p = out / "summary.json"
    write_json(p, result.summary())
    written.append(p)
    p = out / "summary.md"
    write_atomic(p, "# Rule fit\n\n" + fit_table(result))
    written.append(p)
    if not pictures:
        return written
    plt = _pyplot()
    for i, r in enumerate(result.rules):
        if len(r.dofs) != 2:
            continue
        a, b = (_IDX[d] for d in r.dofs)
        ok = np.isfinite(angles_deg[:, a]) & np.isfinite(angles_deg[:, b])
        x, y = angles_deg[ok, b], angles_deg[ok, a]
        fig, ax = plt.subplots(figsize=(4.2, 4.0), dpi=100)
        ax.plot(x, y, ".", ms=4, color="tab:blue", label=f"captured (n={ok.sum()})")
        alpha, beta = r.coefficients
        if r.fitted and abs(alpha) > 1e-9 and x.size:
            xs = np.linspace(x.min(), x.max(), 50)
            line = -(beta * xs + r.offset_deg) / alpha
            band = 2.0 * r.rms_deg / abs(alpha)
            ax.plot(xs, line, "-", color="tab:red",
                    label=f"fit: slope {r.slope:.3f}, rms {r.rms_deg:.2f} deg")
            ax.fill_between(xs, line - band, line + band, color="tab:red", alpha=0.15,
                            label="band: 2 x rms orthogonal distance")
        ax.set_xlabel(f"{r.dofs[1]} (deg)")
        ax.set_ylabel(f"{r.dofs[0]} (deg)")
        ax.set_title(f"rule {i}" + ("" if r.fitted else " (not fitted)"), fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        plt.close(fig)
        p = out / f"rule_{i:02d}_{_slug(r.dofs[0])}__{_slug(r.dofs[1])}.png"
        write_atomic(p, buf.getvalue())
        written.append(p)
    log.info("fit report: %d files in %s", len(written), out)
    return written


def write_eval_report(result, out_dir, pictures=True):
    """Write an evaluation report: ``evaluation.md``, ``evaluation.json``, a bar chart.

    Parameters
    ----------
    result : dict
        From :func:`hand_rig.core.evaluate.evaluate` or ``cross_validate``.
    out_dir : str or os.PathLike
        Output folder (created).
    pictures : bool
        Also draw ``evaluation.png`` (needs matplotlib).

    Returns
    -------
    list of pathlib.Path
    """
    from ..core.evaluate import METHODS, format_table

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    p = out / "evaluation.json"
    write_json(p, result)
    written.append(p)
    p = out / "evaluation.md"
    head = (f"# Evaluation\n\nPinned: {', '.join(result['pins'])}\n\n"
            f"Cross-validation: {result.get('cv', 'none')}; {result['frames']} frames "
            f"({result['skipped_frames']} skipped: a pinned DOF not captured).\n\n")
    write_atomic(p, head + format_table(result))
    written.append(p)
    if not pictures:
        return written
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.0, 3.2), dpi=100)
    rms = [result["methods"][m]["rms_deg"] or 0.0 for m in METHODS]
    p95 = [result["methods"][m]["p95_deg"] or 0.0 for m in METHODS]
    xs = np.arange(len(METHODS))
    ax.bar(xs - 0.2, rms, 0.4, label="RMS")
    ax.bar(xs + 0.2, p95, 0.4, label="95th percentile")
    ax.set_xticks(xs, ["posture model", "rest", "training mean", "linear regr."])
    ax.set_ylabel("error of free DOFs (deg)")
    ax.set_title(f"pins: {result.get('preset', '')}  cv: {result.get('cv', 'none')}",
                 fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    p = out / "evaluation.png"
    write_atomic(p, buf.getvalue())
    written.append(p)
    return written
