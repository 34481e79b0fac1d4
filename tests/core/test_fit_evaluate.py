"""Held-out evaluation of fitted models, and the fit / evaluate commands."""

import json
from pathlib import Path

import numpy as np
import pytest

from hand_rig.cli import main
from hand_rig.core import DOF_NAMES, HandRigError, PostureModel
from hand_rig.core.capture import Capture, read_capture
from hand_rig.core.capture_gen import MOTIONS
from hand_rig.core.evaluate import (
    PIN_PRESETS,
    Baselines,
    cross_validate,
    evaluate,
    format_table,
    pin_dofs,
    random_pin_sets,
)

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples" / "capture"
ANGLE_FILES = [str(SAMPLES / f"{m}.csv") for m in MOTIONS]
IDX = {n: i for i, n in enumerate(DOF_NAMES)}


@pytest.fixture(scope="module")
def captures():
    return [read_capture(p) for p in ANGLE_FILES]


@pytest.mark.parametrize("cv", ["file", "cycle"])
@pytest.mark.parametrize("preset", sorted(PIN_PRESETS))
def test_fitted_model_beats_rest_and_mean_baselines(captures, preset, cv):
    res = cross_validate(captures, pins=preset, cv=cv)
    m = res["methods"]
    assert res["cv"] == cv and res["frames"] > 150
    for stat in ("rms_deg", "p95_deg"):
        assert m["model"][stat] < 0.7 * m["rest"][stat], (preset, cv, stat)
        assert m["model"][stat] < 0.8 * m["mean"][stat], (preset, cv, stat)
    assert len(res["folds"]) == (4 if cv == "file" else 3)
    assert all(m[k]["n"] == m["model"]["n"] for k in m)  # same cells for every method


def test_fitted_model_predicts_followers_almost_to_the_noise(captures):
    # With the middle finger pinned, ring and little follow fitted rules: errors near the
    # noise level (1.2 deg measurement + 0.6 deg rule violation per link of the chain).
    res = cross_validate(captures, pins="paper", cv="cycle")
    per = res["per_dof"]["model"]
    assert per["ring.mcp.flex"] < 4.0 and per["little.pip.flex"] < 6.0
    assert per["ring.mcp.flex"] < 0.2 * res["per_dof"]["mean"]["ring.mcp.flex"]


def test_default_model_is_worse_than_the_fitted_one(captures):
    train = np.concatenate([c.angles_deg for c in captures])
    fitted = cross_validate(captures, pins="paper", cv="file")["methods"]["model"]["rms_deg"]
    default = evaluate(PostureModel.default(), train, train)["methods"]["model"]["rms_deg"]
    assert fitted < default


def test_linear_baseline_is_exact_on_linear_data():
    rng = np.random.default_rng(0)
    x = np.zeros((60, 25))
    x[:, IDX["middle.mcp.flex"]] = rng.uniform(0, 80, 60)
    x[:, IDX["ring.mcp.flex"]] = 0.9 * x[:, IDX["middle.mcp.flex"]] + 4.0
    base = Baselines(x)
    pin = ["middle.mcp.flex"]
    pred = base.predict("linear", x, pin)
    np.testing.assert_allclose(pred[:, IDX["ring.mcp.flex"]], x[:, IDX["ring.mcp.flex"]],
                               atol=1e-9)
    mean = base.predict("mean", x[:2], pin)
    np.testing.assert_allclose(np.delete(mean[0], IDX["middle.mcp.flex"]),
                               np.delete(x.mean(axis=0), IDX["middle.mcp.flex"]))
    assert mean[1, IDX["middle.mcp.flex"]] == x[1, IDX["middle.mcp.flex"]]  # pins as given
    assert not base.predict("rest", x[:3], [])[:, IDX["ring.mcp.flex"]].any()
    # With gaps in the training rows the per-column least squares gives the same answer.
    holes = x.copy()
    holes[:5, IDX["ring.mcp.flex"]] = np.nan
    np.testing.assert_allclose(Baselines(holes).predict("linear", x, pin), pred, atol=1e-9)


def test_linear_baseline_from_moments_equals_least_squares():
    rng = np.random.default_rng(3)
    x = rng.normal(20, 15, (80, 25))
    pin = ["index.mcp.flex", "thumb.ip.flex"]
    fast = Baselines(x).predict("linear", x[:7], pin)
    p = [IDX[n] for n in pin]
    design = np.column_stack([x[:, p], np.ones(80)])
    coef = np.linalg.lstsq(design, x, rcond=None)[0]
    slow = np.column_stack([x[:7, p], np.ones(7)]) @ coef
    slow[:, p] = x[:7, p]
    np.testing.assert_allclose(fast, slow, atol=1e-9)


def test_pca_prior_is_exact_on_data_of_its_rank():
    """Postures spanned by k components: the PCA prior completes them from k pins."""
    rng = np.random.default_rng(1)
    basis = rng.normal(0, 1, (3, 25))
    x = 10.0 + rng.normal(0, 20, (200, 3)) @ basis
    base = Baselines(x, pca_k=3)
    pin = ["index.mcp.flex", "ring.pip.flex", "thumb.tm.abd", "little.dip.flex"]
    pred = base.predict("pca", x[:20], pin)
    np.testing.assert_allclose(pred, x[:20], atol=1e-2)  # to the noise floor sigma^2
    assert np.abs(base.predict("mean", x[:20], pin) - x[:20]).max() > 5.0


def test_pca_prior_uses_every_observed_cell_when_rows_have_gaps():
    """A column missing from most training rows (a device without it, a derived column
    left out) still enters the PCA prior: the moments come from every observed cell."""
    rng = np.random.default_rng(2)
    basis = rng.normal(0, 1, (3, 25))
    x = 10.0 + rng.normal(0, 20, (400, 3)) @ basis
    holes = x.copy()
    holes[:300, 5] = np.nan  # one column seen in a quarter of the rows
    holes[100:, 9] = np.nan  # another in a different quarter: never seen together
    pin = ["index.mcp.flex", "ring.pip.flex", "thumb.tm.abd", "little.dip.flex"]
    pred = Baselines(holes, pca_k=3).predict("pca", x[:20], pin)
    np.testing.assert_allclose(pred, x[:20], atol=0.5)


def test_random_pin_sets_are_seeded_flexions_of_one_to_six():
    pool = [n for n in DOF_NAMES if n.endswith(".flex")]
    a = random_pin_sets(pool, 30, seed=4)
    assert a == random_pin_sets(pool, 30, seed=4) != random_pin_sets(pool, 30, seed=5)
    assert {len(s) for s in a} <= set(range(1, 7)) and len({len(s) for s in a}) > 3
    assert all(set(s) <= set(pool) and list(s) == sorted(s, key=DOF_NAMES.index) for s in a)
    with pytest.raises(HandRigError, match=r"pin_sets: random pin sets need at least 2 DOFs"):
        random_pin_sets(["index.mcp.flex"], 3)
    with pytest.raises(HandRigError, match=r"pin_sets: must be an integer >= 0; got -1"):
        random_pin_sets(pool, -1)


def test_frames_missing_a_pinned_dof_are_skipped(captures):
    test = captures[0].angles_deg.copy()
    test[:5, IDX["middle.mcp.flex"]] = np.nan
    res = evaluate(PostureModel.default(), test, test, pins="paper")
    assert res["skipped_frames"] >= 5
    assert res["frames"] + res["skipped_frames"] == len(test)


def test_pin_presets():
    assert pin_dofs("paper") == tuple(n for n in DOF_NAMES if n.split(".")[0] in
                                      ("thumb", "middle"))
    assert len(pin_dofs("one-per-finger")) == 5
    assert "index.mcp.abd" in pin_dofs("proximal-only")
    assert pin_dofs("index.mcp.flex, ring.pip.flex") == ("index.mcp.flex", "ring.pip.flex")


@pytest.mark.parametrize("spec, match", [
    ("wrist", r"pins: unknown preset or DOF 'wrist'; presets: paper"),
    ("index.mcp.flex,index.mcp.flex", r"pins: a DOF is listed twice"),
    (",", r"pins: no DOF given"),
    (list(DOF_NAMES), r"every DOF is pinned"),
])
def test_pin_errors(spec, match):
    with pytest.raises(HandRigError, match=match):
        pin_dofs(spec)


def test_evaluation_errors(captures):
    x = np.zeros((4, 25))
    x[:, IDX["middle.mcp.flex"]] = np.nan
    with pytest.raises(HandRigError, match=r"t.csv: no frame has every pinned DOF captured "
                                           r"\(middle.mcp.flex is not in the capture\)"):
        evaluate(PostureModel.default(), x, x, pins="index.mcp.flex,middle.mcp.flex",
                 where="t.csv")
    one = Capture("one.csv", np.zeros((6, 25)))
    with pytest.raises(HandRigError, match=r"cv: cross-validation by cycle needs a 'cycle'"):
        cross_validate([one], cv="cycle")
    with pytest.raises(HandRigError, match=r"two.csv: 2 frames cannot make 3 blocks"):
        cross_validate([Capture("two.csv", np.zeros((2, 25)))], cv="block")
    with pytest.raises(HandRigError, match=r"cv: leave-one-file-out needs at least 2 files"):
        cross_validate([one], cv="file")
    with pytest.raises(HandRigError, match=r"cv: cv must be one of auto, file, cycle, block"):
        cross_validate(captures, cv="none")
    with pytest.raises(HandRigError, match=r"score: unknown score 'abd'; expected one of"):
        cross_validate(captures, score="abd")
    with pytest.raises(HandRigError, match=r"pins: the captures have none of the DOFs of "
                                           r"preset 'paper'"):
        flat = np.full((6, 25), np.nan)
        flat[:, IDX["index.mcp.flex"]] = np.arange(6.0)
        evaluate(PostureModel.default(), flat, flat, pins="paper")


def test_a_capture_without_cycles_is_cross_validated_by_blocks(captures):
    plain = Capture("clip", captures[0].angles_deg)  # no cycle numbers (like a BVH clip)
    res = cross_validate([plain], pins="one-per-finger")
    assert res["cv"] == "block" and len(res["folds"]) == 3
    assert res["frames"] + res["skipped_frames"] == plain.n_frames
    m = res["methods"]
    assert m["model"]["rms_deg"] < 0.5 * m["mean"]["rms_deg"]


def test_table_lists_every_method(captures):
    text = format_table(cross_validate(captures[:2], pins="one-per-finger", pin_sets=4))
    assert "by the number of pinned DOFs" in text
    for name in ("posture model", "rest posture", "training mean", "linear regression",
                 "PCA prior"):
        assert name in text


# -- command line -----------------------------------------------------------------------
def test_cli_fit_writes_a_valid_model_and_a_report(tmp_path, capsys):
    out = tmp_path / "fitted.json"
    rep = tmp_path / "report"
    assert main(["fit", *ANGLE_FILES, "--method", "paper", "--out", str(out), "--report",
                 str(rep)]) == 0
    model = PostureModel.from_json(out)
    assert len(model.constraints) == len(PostureModel.anatomical().constraints)
    stdout = capsys.readouterr().out
    assert "| 10 | ring.mcp.flex ~ middle.mcp.flex |" in stdout
    summary = json.loads((rep / "summary.json").read_text())
    assert summary["rules"][10]["slope"] == pytest.approx(0.98, abs=0.02)
    pngs = sorted(rep.glob("rule_*.png"))
    assert len(pngs) == 14  # one per pair rule; single-DOF rules have no scatter
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert "| # | rule |" in (rep / "summary.md").read_text()


def test_cli_fit_propose_and_weighting(tmp_path):
    out = tmp_path / "p.json"
    assert main(["fit", ANGLE_FILES[0], "--method", "paper", "--rules", "propose",
                 "--max-pairs", "5", "--weighting", "paper", "--out", str(out)]) == 0
    model = PostureModel.from_json(out)
    assert len(model.constraints) == 5
    assert max(c.weight for c in model.constraints) == 1.0


def test_cli_fit_markers_input(tmp_path):
    out = tmp_path / "m.json"
    assert main(["fit", str(SAMPLES / "fist_markers.csv"), str(SAMPLES / "fist_markers_2d.csv"),
                 "--method", "paper", "--rules", str(_pairs_file(tmp_path)), "--out",
                 str(out)]) == 0
    c = PostureModel.from_json(out).constraints[0]
    slope = -c.terms["ring.pip.flex"] / c.terms["ring.dip.flex"]
    assert slope == pytest.approx(0.68, abs=0.03)


def _pairs_file(tmp_path):
    p = tmp_path / "pairs.json"
    p.write_text(json.dumps({"pairs": [["ring.dip.flex", "ring.pip.flex"]]}))
    return p


def test_cli_evaluate_prints_the_table_and_writes_a_report(tmp_path, capsys):
    rep = tmp_path / "ev"
    assert main(["evaluate", *ANGLE_FILES, "--pins", "paper", "--pin-sets", "5", "--report",
                 str(rep)]) == 0
    out = capsys.readouterr().out
    assert "pins: paper (9 DOFs); cv: file" in out
    assert "| posture model (gaussian) |" in out and "| PCA prior |" in out
    doc = json.loads((rep / "evaluation.json").read_text())
    assert doc["methods"]["model"]["rms_deg"] < doc["methods"]["mean"]["rms_deg"]
    assert len(doc["random"]["sets"]) == 5 and doc["random"]["per_size"]
    assert (rep / "evaluation.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["evaluate", ANGLE_FILES[0], "--model", "default", "--cv", "none",
                 "--json", "--pin-sets", "0"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["cv"] == "none" and doc["pins"][0] == "thumb.tm.flex" and "random" not in doc


@pytest.mark.parametrize("argv, match", [
    (["fit", "{radians}", "--out", "{out}"], "angles look like radians"),
    (["fit", "{missing}", "--out", "{out}"], "cannot read file"),
    (["fit", ANGLE_FILES[0], "--method", "paper", "--rules", "{missing}", "--out", "{out}"],
     "cannot read file"),
    (["fit", ANGLE_FILES[0], "--method", "paper", "--rules", "propose", "--min-r", "1.1",
      "--out", "{out}"], "min_abs_r: must be a number in [0, 1]"),
    (["fit", ANGLE_FILES[2], "--method", "paper", "--rules", "propose", "--min-r", "1.0",
      "--out", "{out}"], "no DOF pair correlates with |r| >= 1"),
    (["fit", ANGLE_FILES[0], "--rules", "propose", "--out", "{out}"],
     "--rules: --rules applies to --method paper (method gaussian fits every coupling"),
    (["fit", ANGLE_FILES[0], "--method", "sparse", "--rules", "{missing}", "--out", "{out}"],
     "--rules: --rules applies to --method paper (method sparse"),
    (["fit", ANGLE_FILES[0], "--out", "{nodir}"], "--out: folder"),
    (["evaluate", ANGLE_FILES[0], "--pins", "knuckles"], "unknown preset or DOF"),
    (["evaluate", ANGLE_FILES[0], "--cv", "none"], "--cv: --cv none evaluates a given model"),
    (["evaluate", *ANGLE_FILES[:2], "--pin-sets", "-3"], "pin_sets: must be an integer >= 0"),
])
def test_cli_errors_are_one_line_and_exit_2(tmp_path, capsys, argv, match):
    rad = tmp_path / "rad.csv"
    rad.write_text("index.mcp.flex,index.pip.flex\n0.1,0.2\n1.2,1.5\n")
    subs = {"{radians}": str(rad), "{out}": str(tmp_path / "o.json"),
            "{missing}": str(tmp_path / "missing.json"),
            "{nodir}": str(tmp_path / "missing" / "dir" / "o.json")}
    assert main([subs.get(a, a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.json").exists()  # nothing half-written
    assert not (tmp_path / "missing").exists()


def test_marker_captures_fit_and_evaluate():
    caps = [read_capture(SAMPLES / "fist_markers.csv"),
            read_capture(SAMPLES / "fist_markers_2d.csv")]
    res = cross_validate(caps, pins="one-per-finger", cv="cycle")
    m = res["methods"]
    assert m["model"]["rms_deg"] < 0.3 * m["mean"]["rms_deg"]
    assert m["model"]["rms_deg"] < 0.2 * m["rest"]["rms_deg"]


def test_report_without_matplotlib_says_so_before_writing_anything(tmp_path, capsys,
                                                                    monkeypatch):
    import sys

    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import fails as if not installed
    out = tmp_path / "m.json"
    assert main(["fit", ANGLE_FILES[0], "--out", str(out), "--report", str(tmp_path / "r")]) == 2
    assert "--report: the picture report needs matplotlib" in capsys.readouterr().err
    assert not out.exists()
    assert main(["fit", ANGLE_FILES[0], "--method", "paper", "--out", str(out), "--report",
                 str(tmp_path / "r"), "--no-pictures"]) == 0
    assert (tmp_path / "r" / "summary.md").exists() and not list((tmp_path / "r").glob("*.png"))


def test_bvh_without_blender_is_a_clear_error(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "bpy", None)  # as in a Python without Blender
    p = tmp_path / "clip.bvh"
    p.write_text("HIERARCHY\n")
    assert main(["fit", str(p), "--out", str(tmp_path / "o.json")]) == 2
    assert "clip.bvh: BVH input needs Blender's Python (bpy)" in capsys.readouterr().err
