"""The default fit (method "gaussian"/"sparse"): estimation, encoding, cleaning, real data."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hand_rig.core import DOF_NAMES, HandRigError, PostureModel
from hand_rig.core.capture import Capture, read_capture
from hand_rig.core.evaluate import cross_validate
from hand_rig.core.fit import fit_model
from hand_rig.core.fit.clean import clean_captures
from hand_rig.core.fit.encode import pair_rules
from hand_rig.core.fit.gaussian import (
    completion_sse,
    cv_pin_masks,
    recording_moments,
)
from hand_rig.core.fit.sparse import spanning_forest, tree_precision

ROOT = Path(__file__).resolve().parents[2]
LEAP = sorted((ROOT / "samples" / "capture" / "leap").glob("*.csv"))
IDX = {n: i for i, n in enumerate(DOF_NAMES)}
N = len(DOF_NAMES)
FINGER_FLEX = [f"{f}.{j}.flex" for f in ("index", "middle", "ring", "little")
               for j in ("mcp", "pip", "dip")]
COLS = np.array([IDX[n] for n in FINGER_FLEX])


def _synthetic(n_rec=6, frames=400, seed=0, cov=None, mean=None):
    """Recordings of a known Gaussian over the 12 finger flexions (others NaN).

    Spreads of 7-15 degrees around 25-50 degrees keep every frame anatomical, so the
    cleaning drops nothing.
    """
    rng = np.random.default_rng(seed)
    d = len(COLS)
    if cov is None:
        a = rng.normal(0, 1, (d, 3))
        cov = 25.0 * a @ a.T + 25.0 * np.eye(d)
    mean = np.linspace(25, 50, d) if mean is None else mean
    caps = []
    for r in range(n_rec):
        x = np.full((frames, N), np.nan)
        x[:, COLS] = rng.multivariate_normal(mean, cov, frames)
        caps.append(Capture(f"rec{r}", x))
    return caps, mean, cov


def _conditional(mean, cov, pinned, values):
    f = [i for i in range(len(mean)) if i not in pinned]
    b = np.linalg.solve(cov[np.ix_(pinned, pinned)], cov[np.ix_(pinned, f)])
    out = mean.copy()
    out[f] = mean[f] + (values - mean[pinned]) @ b
    out[pinned] = values
    return out


def test_the_model_is_the_fitted_gaussian_exactly():
    """Without limits, pins give the fitted Gaussian's conditional mean (encode is exact)."""
    caps, _, _ = _synthetic()
    res = fit_model(caps)
    model = res.model
    names = res.details["captured"]
    assert names == FINGER_FLEX
    mean = np.array([res.details["mean_deg"][n] for n in names])
    np.testing.assert_allclose(model.natural_posture()[COLS], mean, atol=1e-6)
    # The model's marginal over the captured DOFs is proportional to the fitted covariance.
    h = model.hessian()
    marg = np.linalg.inv(h)[np.ix_(COLS, COLS)]
    rng = np.random.default_rng(1)
    for _ in range(5):
        pinned = sorted(rng.choice(len(COLS), size=int(rng.integers(1, 6)), replace=False))
        values = mean[pinned] + rng.normal(0, 20, len(pinned))
        want = _conditional(mean, marg, pinned, values)
        got = model.solve(pins={names[i]: float(v) for i, v in zip(pinned, values)},
                          use_limits=False).angles[COLS]
        np.testing.assert_allclose(got, want, atol=1e-6)
    assert np.all(model.stiffness > 0) and np.isfinite(model.rest_deg).all()


def test_with_much_data_the_fit_recovers_the_generating_gaussian():
    caps, mean, cov = _synthetic(n_rec=8, frames=3000, seed=2)
    res = fit_model(caps)
    assert sum(res.details["dropped"].values()) < 0.001 * 8 * 3000  # Gaussian tails only
    assert res.details["lam"] <= 0.05  # little shrinkage is needed
    got = np.array([res.details["mean_deg"][n] for n in FINGER_FLEX])
    np.testing.assert_allclose(got, mean, atol=2.0)
    sd = np.array([res.details["sd_deg"][n] for n in FINGER_FLEX])
    np.testing.assert_allclose(sd, np.sqrt(np.diag(cov)), rtol=0.12)


def test_dofs_the_captures_lack_keep_the_base_springs_limits_and_rules():
    caps, _, _ = _synthetic(n_rec=4, frames=300, seed=3)
    base = PostureModel.anatomical()
    model = fit_model(caps, base=base).model
    absent = [k for k in range(N) if k not in set(COLS.tolist())]
    np.testing.assert_array_equal(model.stiffness[absent], base.stiffness[absent])
    np.testing.assert_array_equal(model.min_deg, base.min_deg)
    np.testing.assert_array_equal(model.max_deg, base.max_deg)
    np.testing.assert_array_equal(model.rest_deg[absent], base.rest_deg[absent])
    captured = set(FINGER_FLEX)
    kept = [c for c in base.constraints if any(n not in captured for n in c.terms)]
    assert all(c in model.constraints for c in kept)  # verbatim
    # Given every captured DOF, the others follow the base model's own conditional.
    pins = {n: 30.0 + 3 * i for i, n in enumerate(FINGER_FLEX)}
    np.testing.assert_allclose(model.solve(pins=pins, use_limits=False).angles,
                               base.solve(pins=pins, use_limits=False).angles, atol=1e-6)


def test_sparse_fit_couples_only_tree_pairs_with_readable_rules():
    caps, _, _ = _synthetic(n_rec=5, frames=400, seed=4)
    res = fit_model(caps, method="sparse", pairs="anatomical")
    pairs = {tuple(sorted(p[:2])) for p in res.details["pairs"]}
    # the anatomical pairs among finger flexions: DIP-PIP, PIP-MCP per finger, adjacent MCPs
    assert len(pairs) == 11
    new = [c for c in res.model.constraints if c.source.startswith("fitted (sparse")]
    assert new and all(len(c.terms) == 2 for c in new)
    assert {tuple(sorted(c.terms)) for c in new} == pairs
    h = res.model.hessian()[np.ix_(COLS, COLS)]
    for i in range(len(COLS)):
        for j in range(i + 1, len(COLS)):
            if tuple(sorted((FINGER_FLEX[i], FINGER_FLEX[j]))) not in pairs:
                assert abs(h[i, j]) < 1e-9 * abs(h[i, i])
    chow_liu = fit_model(caps, method="sparse")
    assert len(chow_liu.details["pairs"]) == len(COLS) - 1  # a spanning tree


def test_tree_precision_matches_the_covariance_on_edges_and_nodes():
    rng = np.random.default_rng(5)
    a = rng.normal(0, 1, (6, 6))
    cov = a @ a.T + np.eye(6)
    edges = [(0, 1), (1, 2), (1, 3), (3, 4), (4, 5)]
    h = tree_precision(cov, edges)
    c = np.linalg.inv(h)
    for i, j in edges:
        np.testing.assert_allclose(c[np.ix_([i, j], [i, j])], cov[np.ix_([i, j], [i, j])],
                                   rtol=1e-9)
    kept, dropped = spanning_forest(edges + [(0, 2)], cov / np.sqrt(np.outer(np.diag(cov),
                                                                               np.diag(cov))))
    assert len(kept) == 5 and len(dropped) == 1
    springs, rules = pair_rules(h, [f"d{i}" for i in range(6)])
    rebuilt = np.diag(springs)
    for terms, w in rules:
        v = np.array([terms.get(f"d{i}", 0.0) for i in range(6)])
        rebuilt += w * np.outer(v, v)
    np.testing.assert_allclose(rebuilt, h, atol=1e-9)
    assert np.all(springs > 0)
    # A positive definite matrix that is no H-matrix: I + 0.3 C with C the Paley conference
    # matrix of order 6 (eigenvalues 1 +- 0.3 sqrt 5 > 0; its comparison matrix has 1 - 1.5).
    chi = {0: 0, 1: 1, 4: 1, 2: -1, 3: -1}
    c = np.zeros((6, 6))
    c[0, 1:] = c[1:, 0] = 1
    for i in range(1, 6):
        for j in range(1, 6):
            c[i, j] = chi[(j - i) % 5]
    m = np.eye(6) + 0.3 * c
    assert np.linalg.eigvalsh(m)[0] > 0
    with pytest.raises(HandRigError, match=r"method: the fitted couplings cannot be written "
                                           r"as springs and pair rules"):
        pair_rules(m, [f"d{i}" for i in range(6)])


def test_completion_error_from_moments_equals_the_error_over_frames():
    caps, _, _ = _synthetic(n_rec=3, frames=200, seed=6)
    cleaned = clean_captures(caps, PostureModel.anatomical())
    moms = recording_moments(cleaned.recordings, COLS)
    rng = np.random.default_rng(7)
    a = rng.normal(0, 1, (12, 12))
    cov = a @ a.T + 5 * np.eye(12)
    mean = rng.normal(20, 5, 12)
    masks = cv_pin_masks(12, seed=3, n_sets=10)
    sse, cells = completion_sse(mean, cov, moms[0], masks)
    x = cleaned.recordings[0].angles_deg[:, COLS]
    direct = 0.0
    for m in masks:
        p = np.flatnonzero(m)
        for row in x:
            pred = _conditional(mean, cov, list(p), row[p])
            direct += np.sum((pred - row) ** 2)
    assert sse == pytest.approx(direct / x.shape[0], rel=1e-9)
    assert cells == int((~masks).sum())


def test_missing_cells_are_filled_by_em():
    caps, _, _ = _synthetic(n_rec=4, frames=600, seed=8)
    full = fit_model(caps).details
    rng = np.random.default_rng(9)
    holey = []
    for c in caps:
        x = c.angles_deg.copy()
        cells = rng.random(x.shape) < 0.1
        cells[:, [k for k in range(N) if k not in set(COLS.tolist())]] = False
        x[cells] = np.nan
        holey.append(Capture(c.name, x))
    # one recording without the little finger's DIP at all (a device without that column)
    holey[1].angles_deg[:, IDX["little.dip.flex"]] = np.nan
    res = fit_model(holey).details
    for n in FINGER_FLEX:
        assert res["mean_deg"][n] == pytest.approx(full["mean_deg"][n], abs=1.5)
        assert res["sd_deg"][n] == pytest.approx(full["sd_deg"][n], rel=0.1)


def test_calibration_offsets_between_devices_are_removed_and_reported():
    caps, _, _ = _synthetic(n_rec=6, frames=300, seed=10)
    shifted = []
    for i, c in enumerate(caps):
        x = c.angles_deg.copy()
        if i >= 3:
            x[:, IDX["index.mcp.flex"]] += 25.0  # the second device reads index MCP +25 deg
        shifted.append(Capture(c.name, x))
    plain = fit_model(shifted).details
    dev = fit_model(shifted, devices=["a"] * 3 + ["b"] * 3).details
    off = dev["device_offsets_deg"]
    assert set(off) == {"a", "b"}
    assert off["b"]["index.mcp.flex"] - off["a"]["index.mcp.flex"] == pytest.approx(25, abs=4)
    assert dev["sd_deg"]["index.mcp.flex"] < plain["sd_deg"]["index.mcp.flex"]


def _smooth(frames=100, seed=11):
    """A 100 Hz-like recording: every finger flexion a slow sinusoid."""
    t = np.arange(frames) / 100.0
    rng = np.random.default_rng(seed)
    x = np.full((frames, N), np.nan)
    for k in COLS:
        x[:, k] = 30 + 25 * np.sin(2 * np.pi * rng.uniform(0.3, 0.8) * t + rng.uniform(0, 6))
    return x


def test_cleaning_drops_repeats_spikes_and_lost_tracking_with_a_report_line():
    x = _smooth()
    x[11] = x[10]  # a repeated frame (a tracker resent the last hand)
    x[40, IDX["ring.pip.flex"]] += 60.0  # a one-frame spike
    x[70, IDX["index.dip.flex"]] = 200.0  # lost tracking: far beyond the DIP limit 80
    cleaned = clean_captures([Capture("clip.csv", x)], PostureModel.anatomical())
    text = "\n".join(cleaned.report)
    assert "clip.csv: dropped 1 of 100 frames: repeated frame" in text
    assert "clip.csv: dropped 1 of 100 frames: lost tracking (e.g. index.dip.flex 200 deg, " \
           "120 deg beyond its limit 80)" in text
    assert "clip.csv: dropped 1 of 100 frames: one-frame spike (> 25 deg away from both " \
           "neighbours)" in text
    assert cleaned.n_frames == 97
    # Frames far apart in time (or shuffled) are not tested for spikes.
    shuffled = x[np.random.default_rng(0).permutation(100)]
    assert "spike" not in " ".join(clean_captures([Capture("s.csv", shuffled)],
                                                  PostureModel.anatomical()).report)
    res = fit_model([Capture("clip.csv", x)])
    assert any("repeated frame" in w for w in res.warnings)
    assert res.details["dropped"]


def test_dead_columns_one_dof_and_too_few_frames():
    caps, _, _ = _synthetic(n_rec=2, frames=50, seed=12)
    x = caps[0].angles_deg.copy()
    x[:, IDX["thumb.tm.abd"]] = 12.0  # constant
    res = fit_model([Capture("a.csv", x), caps[1]])
    assert "thumb.tm.abd: not fitted (never moves (range 0 deg < 1)); kept from the base " \
           "model" in res.warnings
    assert "thumb.tm.abd" not in res.details["captured"]
    flat = np.full((20, N), 5.0)
    with pytest.raises(HandRigError, match=r"captures: no DOF moves in the captures: nothing "
                                           r"to fit \(every column is missing or constant\)"):
        fit_model([Capture("flat.csv", flat)])
    few = _smooth(frames=6)
    with pytest.raises(HandRigError, match=r"captures: 6 frames for (\d+) captured DOFs: a fit "
                                           r"needs at least \d+ frames \(more frames, or "
                                           r"--method paper"):
        fit_model([Capture("few.csv", few)])
    one = np.full((40, N), np.nan)
    one[:, IDX["index.mcp.flex"]] = np.linspace(0, 60, 40)
    res = fit_model([Capture("one.csv", one)])
    assert any("only one DOF captured (index.mcp.flex)" in w for w in res.warnings)
    assert res.model.natural_posture()[IDX["index.mcp.flex"]] == pytest.approx(30.0, abs=1e-6)
    with pytest.raises(HandRigError, match=r"pairs: unknown pair source 'all'"):
        fit_model(caps, method="sparse", pairs="all")


def test_derived_columns_are_not_fitted_and_keep_the_anatomical_coupling():
    """Leap writes DIP = PIP, a glove DIP = 0.63 PIP: rules of the device, not of the hand."""
    from hand_rig.core.fit.clean import blank_derived, derived_columns

    caps, _, _ = _synthetic(n_rec=3, frames=200, seed=5)
    rng = np.random.default_rng(1)
    for c in caps:
        x = c.angles_deg
        x[:, IDX["index.dip.flex"]] = x[:, IDX["index.pip.flex"]]  # Leap's hand model
        x[:, IDX["ring.dip.flex"]] = 0.63 * x[:, IDX["ring.pip.flex"]] + rng.normal(0, 0.05, 200)
        # Measured, strongly coupled (r ~ 0.95): not derived.
        x[:, IDX["middle.dip.flex"]] = (0.7 * x[:, IDX["middle.pip.flex"]]
                                        + rng.normal(0, 3.0, 200))
    found = {(DOF_NAMES[k], DOF_NAMES[j]) for k, j, *_ in derived_columns(caps[0].angles_deg)}
    assert found == {("index.dip.flex", "index.pip.flex"), ("ring.dip.flex", "ring.pip.flex")}
    res = fit_model(caps, derived="drop")
    assert res.model.provenance["options"]["derived"] == "drop"
    assert any(w.startswith("rec0: index.dip.flex not used: derived, not measured (= 1.000 x "
                            "index.pip.flex +0.00 deg") for w in res.warnings)
    assert any("rec2: ring.dip.flex not used: derived, not measured (= 0.63" in w
               and "x ring.pip.flex" in w for w in res.warnings)
    assert "index.dip.flex" not in res.details["captured"]
    assert "middle.dip.flex" in res.details["captured"]
    # A pinned PIP moves the DIP as the base model couples them, not as the device did.
    base = PostureModel.anatomical()
    pins = {"index.pip.flex": 60.0}
    got = res.model.solve(pins=pins).angles_deg["index.dip.flex"]
    ref = base.solve(pins=pins).angles_deg["index.dip.flex"]
    assert got < 50.0 and abs(got - ref) < 15.0
    blanked, lines = blank_derived(caps)
    assert len(lines) == 6 and np.isnan(blanked[1].angles_deg[:, IDX["index.dip.flex"]]).all()
    assert np.isfinite(caps[1].angles_deg[:, IDX["index.dip.flex"]]).all()  # copies
    # By default the fit models the device's output, its rule included (reported).
    kept = fit_model(caps)
    assert kept.model.provenance["options"]["derived"] == "keep"
    assert any(w.startswith("rec0: index.dip.flex looks derived, not measured (= 1.000 x "
                            "index.pip.flex +0.00 deg") and w.endswith(
                                "fitted as recorded (--derived drop leaves it out)")
               for w in kept.warnings)
    assert "index.dip.flex" in kept.details["captured"]
    got = kept.model.solve(pins=pins).angles_deg["index.dip.flex"]
    assert got == pytest.approx(60.0, abs=2.0)
    with pytest.raises(HandRigError, match=r"derived: derived must be one of drop, keep; got "
                                           r"'blank'"):
        fit_model(caps, derived="blank")


def test_derived_columns_are_found_on_the_frames_that_have_both():
    """Gaps in either column: the rule is measured on the frames with both, as a direct
    least-squares line through those frames gives it."""
    from hand_rig.core.fit.clean import derived_columns

    caps, _, _ = _synthetic(n_rec=1, frames=300, seed=7)
    x = caps[0].angles_deg.copy()
    x[:, IDX["index.dip.flex"]] = 0.9 * x[:, IDX["index.pip.flex"]] + 3.0
    x[::3, IDX["index.dip.flex"]] = np.nan
    x[1::7, IDX["index.pip.flex"]] = np.nan
    x[:, IDX["middle.dip.flex"]] = 0.8 * x[:, IDX["middle.pip.flex"]] + np.sin(
        np.arange(300)) * 2.0  # measured: 2 deg of its own
    found = derived_columns(x)
    assert [(DOF_NAMES[k], DOF_NAMES[j]) for k, j, *_ in found] == [
        ("index.dip.flex", "index.pip.flex")]
    _, _, slope, offset, resid = found[0]
    ok = np.isfinite(x[:, IDX["index.dip.flex"]]) & np.isfinite(x[:, IDX["index.pip.flex"]])
    ref = np.polyfit(x[ok, IDX["index.pip.flex"]], x[ok, IDX["index.dip.flex"]], 1)
    assert slope == pytest.approx(ref[0], abs=1e-9) and offset == pytest.approx(ref[1], abs=1e-7)
    assert resid < 1e-5


# -- the real recordings ----------------------------------------------------------------
@pytest.fixture(scope="module")
def leap():
    return [read_capture(p) for p in LEAP]


def test_on_real_recordings_the_fit_beats_per_pin_set_regression_and_pca(leap):
    """Leave one Leap recording out (issue 12's protocol): paper's pins and 30 random sets."""
    res = cross_validate(leap, pins="paper", pin_sets=30, seed=0)
    paper, rnd = res["methods"], res["random"]["methods"]
    assert res["cv"] == "file" and len(res["folds"]) == 4
    assert paper["model"]["rms_deg"] < paper["linear"]["rms_deg"] - 1.0
    assert rnd["model"]["rms_deg"] < rnd["linear"]["rms_deg"] - 2.0
    assert rnd["model"]["rms_deg"] < rnd["pca"]["rms_deg"] - 0.5
    for m in ("mean", "rest"):
        assert paper["model"]["rms_deg"] < paper[m]["rms_deg"]
        assert rnd["model"]["rms_deg"] < rnd[m]["rms_deg"]


def test_evaluate_measured_only_leaves_the_derived_cells_out(capsys):
    from hand_rig.cli import main

    argv = ["evaluate", *map(str, LEAP[:2]), "--pin-sets", "2", "--json"]
    assert main(argv) == 0
    every = json.loads(capsys.readouterr().out)
    assert main(argv + ["--measured-only"]) == 0
    captured = capsys.readouterr()
    only = json.loads(captured.out)
    assert "grab.csv: index.dip.flex not used: derived, not measured (= 1.008 x " \
        "index.pip.flex" in captured.err
    assert "thumb.ip.flex" in every["pins"] and "thumb.ip.flex" not in only["pins"]
    assert 0 < only["methods"]["model"]["n"] < every["methods"]["model"]["n"]


def test_the_shipped_default_is_what_the_script_fits():
    """scripts/fit_default_model.py reproduces hand_rig/core/data/default_model.json."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import fit_default_model
    finally:
        sys.path.pop(0)
    fresh = fit_default_model.fit_default().model
    shipped = PostureModel.default()
    np.testing.assert_allclose(fresh.stiffness, shipped.stiffness, rtol=1e-6)
    np.testing.assert_allclose(fresh.rest_deg, shipped.rest_deg, atol=1e-6)
    np.testing.assert_allclose(fresh.hessian(), shipped.hessian(), rtol=1e-6, atol=1e-9)
    a, b = dict(fresh.provenance), dict(shipped.provenance)
    for d in (a, b):
        d.pop("date")
        d.pop("hand_rig_version")
    assert json.loads(json.dumps(a)) == b


def test_fit_command_writes_a_v2_model_with_provenance(tmp_path, capsys):
    from hand_rig.cli import main

    out = tmp_path / "m.json"
    rep = tmp_path / "rep"
    assert main(["fit", *map(str, LEAP), "--out", str(out), "--report", str(rep)]) == 0
    text = capsys.readouterr().out
    # 15 DOFs: Leap's derived DIP and thumb IP columns are fitted as recorded by default.
    assert "Fitted a gaussian model of 15 DOFs to 1121 frames of 4 recording(s)." in text
    assert "| index.pip.flex |" in text and "Strongest couplings" in text
    doc = json.loads(out.read_text())
    assert doc["version"] == 2 and doc["provenance"]["method"] == "gaussian"
    assert {p.name for p in rep.iterdir()} == {"summary.json", "summary.md", "couplings.png",
                                              "cv.png"}
    out2 = tmp_path / "s.json"
    assert main(["fit", *map(str, LEAP), "--method", "sparse", "--devices", "folder",
                 "--derived", "drop", "--out", str(out2)]) == 0
    assert "Fitted a sparse model of 11 DOFs to 1121 frames" in capsys.readouterr().out
    prov = PostureModel.from_json(out2).provenance
    assert prov["method"] == "sparse" and prov["options"]["derived"] == "drop"


def test_solve_output_is_strict_json():
    out = subprocess.run([sys.executable, "-m", "hand_rig", "solve", "--pin",
                          "index.mcp.flex=359", "--torque", "ring.pip.flex=999999"],
                         capture_output=True, text=True, cwd=ROOT, check=True)
    doc = json.loads(out.stdout, parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert doc["angles_deg"]["index.mcp.flex"] == 359
