"""Dataset core: per-sample seeds, shard independence, resume after SIGKILL, errors."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hand_rig.core import PostureModel
from hand_rig.core.dataset import (
    generate,
    layout,
    parse_config,
    parse_shard,
    sample_rng,
    shard_indices,
)
from hand_rig.core.dataset.config import config_hash, load_config
from hand_rig.core.dataset.runner import check_count_seed
from hand_rig.core.dataset.sampler import Sampler
from hand_rig.core.errors import HandRigError
from hand_rig.core.skeleton import DOF_NAMES

ROOT = Path(__file__).resolve().parents[2]
CFG = parse_config({"render": {"resolution": [64, 48]}})


def _tree(d):
    """Relative path -> bytes of every annotation and the dataset info."""
    d = Path(d)
    out = {str(p.relative_to(d)): p.read_bytes() for p in (d / "annotations").rglob("*.json")}
    out["dataset.json"] = (d / "dataset.json").read_bytes()
    return out


def _manifest_indices(d):
    """Indices of the valid manifest lines (a line cut by a kill is skipped, as on resume)."""
    return sorted(layout.read_manifest(Path(d)))


# -- seeds -----------------------------------------------------------------------------------
def test_sample_rng_is_a_pure_function_of_seed_and_index():
    a = sample_rng(7, 3).random(5)
    assert np.array_equal(a, sample_rng(7, 3).random(5))
    assert not np.array_equal(a, sample_rng(7, 4).random(5))
    assert not np.array_equal(a, sample_rng(8, 3).random(5))
    # SeedSequence([seed, index]) exactly, as documented.
    ref = np.random.Generator(np.random.PCG64(np.random.SeedSequence([7, 3]))).random(5)
    assert np.array_equal(a, ref)


def test_draw_does_not_depend_on_what_was_drawn_before():
    s1 = Sampler(CFG, PostureModel.default())
    s2 = Sampler(CFG, PostureModel.default())
    for i in (5, 1, 9):
        s1.draw(11, i)
    a, b = s1.draw(11, 4), s2.draw(11, 4)
    assert np.array_equal(a.pose, b.pose)
    assert np.array_equal(a.camera.matrix_world, b.camera.matrix_world)
    assert a.light == b.light and a.skin_rgb == b.skin_rgb and a.side == b.side


def test_samples_are_natural_postures_within_limits_and_framed():
    model = PostureModel.default()
    s = Sampler(CFG, model)
    sides, inside = [], 0
    for i in range(150):
        smp = s.draw(1, i)
        ang = smp.pose[6:]
        free = np.array([n not in smp.pins for n in DOF_NAMES])
        assert np.all(ang[free] >= model.min_deg[free] - 1e-6)
        assert np.all(ang[free] <= model.max_deg[free] + 1e-6)
        # The solve is the equilibrium: same answer as solving the recorded inputs (with
        # the hand's capsules kept apart).
        ref = model.solve(torques=smp.torques, pins=smp.pins or None,
                          avoid_contact=s.proxies(smp.side)).angles
        assert np.allclose(ang, ref)
        assert 0 <= len(smp.pins) <= 3
        uv, xyz = smp.camera.project(smp.keypoints_world)
        assert np.all(xyz[:, 2] > 0)
        inside += np.all((uv >= 0) & (uv <= [64, 48]))
        sides.append(smp.side)
    assert 0.35 < sides.count("R") / len(sides) < 0.65  # both hands, evenly
    assert inside >= 140  # framing keeps (nearly) every hand in view


@pytest.mark.parametrize("which", ["default", "anatomical"])
def test_posture_distribution_follows_the_documented_grip(which):
    model = getattr(PostureModel, which)()
    cfg = parse_config({"posture": {"grip": [1.0, 1.0], "flex_sigma_deg": 0, "abd_sigma_deg": 0,
                                    "pins": [0, 0], "use_limits": False,
                                    "avoid_contact": False}})
    smp = Sampler(cfg, model).draw(0, 0)
    flex = np.array([n.endswith(".flex") for n in DOF_NAMES])
    # The torques are those whose equilibrium closes every flexion by grip_flex_deg from
    # the model's natural posture, and leaves the abductions there.
    target = model.natural_posture() + 70.0 * flex
    np.testing.assert_allclose(smp.torques, model.hessian() @ (target - model.natural_posture()),
                               atol=1e-9)
    np.testing.assert_allclose(smp.pose[6:], target, atol=1e-6)


def test_posture_noise_has_the_configured_spreads_and_the_model_correlations():
    model = PostureModel.default()
    cfg = parse_config({"posture": {"grip": [0.0, 0.0], "flex_sigma_deg": 12,
                                    "abd_sigma_deg": 5, "pins": [0, 0], "use_limits": False,
                                    "avoid_contact": False}})
    smp = Sampler(cfg, model)
    poses = np.array([smp.draw(3, i).pose[6:] for i in range(1500)])
    flex = np.array([n.endswith(".flex") for n in DOF_NAMES])
    sd = poses.std(axis=0)
    np.testing.assert_allclose(sd[flex], 12.0, rtol=0.1)
    np.testing.assert_allclose(sd[~flex], 5.0, rtol=0.1)
    cov = np.linalg.inv(model.hessian())
    want = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    np.testing.assert_allclose(np.corrcoef(poses.T), want, atol=0.08)


def _leap():
    from hand_rig.core.capture import read_capture

    return [read_capture(p).angles_deg
            for p in sorted((ROOT / "samples/capture/leap").glob("*.csv"))]


def test_default_postures_are_distributed_as_the_bundled_real_captures():
    """scripts/fit_sampler_posture.py chose the posture defaults on the bundled Leap clips:
    the default config's hands open and close as those recordings do; the previous
    default (grip up to 1: every flexion closed by up to 70 deg more) closed them far more."""
    from hand_rig.core.evaluate.distribution import closure_index, posture_distance

    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        from fit_sampler_posture import sampled
    finally:
        sys.path.pop(0)
    model = PostureModel.default()
    recs = _leap()
    now = sampled({}, model, n=300)
    before = sampled({"grip": [-0.3, 1.0]}, model, n=300)
    d_now, d_before = posture_distance(now, recs), posture_distance(before, recs)
    assert d_now["closure_deg"] < 4.0 and d_now["per_dof_deg"] < 9.0
    assert d_before["closure_deg"] > 12.0 and d_before["per_dof_deg"] > 12.0
    real = np.concatenate([closure_index(r) for r in recs])
    assert abs(np.median(closure_index(now)) - np.median(real)) < 5.0
    assert np.median(closure_index(before)) > np.median(real) + 10.0


def test_posture_distance_errors_name_the_input():
    from hand_rig.core.evaluate.distribution import closure_index, posture_distance

    recs = _leap()
    with pytest.raises(HandRigError, match=r"angles_deg: expected postures of shape \(N, 25\)"):
        closure_index(np.zeros((3, 24)))
    with pytest.raises(HandRigError, match="samples: no sampled postures to compare"):
        posture_distance(np.zeros((0, 25)), recs)
    with pytest.raises(HandRigError, match="recordings: no recording to compare with"):
        posture_distance(np.zeros((4, 25)), [])
    thumb_only = np.full((5, 25), np.nan)
    thumb_only[:, DOF_NAMES.index("thumb.mcp.flex")] = 10.0
    with pytest.raises(HandRigError, match=r"recordings: recording 1 has none of the finger "
                                           r"flexions \(index.mcp.flex"):
        posture_distance(np.zeros((4, 25)), [recs[0], thumb_only])
    # identical sets are at distance 0
    d = posture_distance(recs[0], [recs[0]])
    assert d["closure_deg"] == pytest.approx(0.0, abs=1e-9)
    assert d["per_dof_deg"] == pytest.approx(0.0, abs=1e-9)


# -- shards ----------------------------------------------------------------------------------
def test_shard_spec_and_blocks():
    assert parse_shard(None) == (0, 1)
    assert parse_shard(" 2 / 5 ") == (2, 5)
    blocks = [list(shard_indices(11, (i, 4))) for i in range(4)]
    assert sum(blocks, []) == list(range(11))


@pytest.mark.parametrize("spec, msg", [("3", "expected I/N"), ("a/b", "expected I/N"),
                                       ("3/3", "0 <= I < N"), ("0/0", "N >= 1"),
                                       ("-1/2", "expected I/N")])
def test_bad_shard_spec(spec, msg):
    with pytest.raises(HandRigError, match=rf"--shard: .*{msg}"):
        parse_shard(spec)


def test_same_annotations_whatever_the_shard_layout(tmp_path):
    one, three = tmp_path / "one", tmp_path / "three"
    generate(one, count=10, seed=3, config=CFG)
    for i in (2, 0, 1):  # any order; fresh shards need no --resume in a shared directory
        generate(three, count=10, seed=3, config=CFG, shard=(i, 3))
    assert _tree(one) == _tree(three)
    # a shard run again without --resume is refused (its own samples are finished)
    with pytest.raises(HandRigError, match="finished samples of this shard; pass --resume"):
        generate(three, count=10, seed=3, config=CFG, shard=(1, 3))
    assert _manifest_indices(three) == list(range(10))
    ann = json.loads((one / "annotations/00000/000000004.json").read_text())
    assert ann["seed_sequence"] == [3, 4]
    assert ann["config_hash"] == json.loads((one / "dataset.json").read_text())["config_hash"]
    assert ann["hand_rig_version"] and ann["visible"] is None  # not rendered


# -- resume ----------------------------------------------------------------------------------
def test_resume_after_sigkill_is_byte_identical(tmp_path):
    ref, run = tmp_path / "ref", tmp_path / "run"
    count = 400
    cmd = [sys.executable, "-m", "hand_rig", "dataset", "--annotations-only", "--count",
           str(count), "--seed", "5", "--out", str(run)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    manifest = run / "manifest.jsonl"
    try:
        while proc.poll() is None:
            if manifest.exists() and manifest.read_bytes().count(b"\n") >= 20:
                break
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    killed_at = len(_manifest_indices(run))
    assert 20 <= killed_at < count
    # A kill can leave a truncated manifest line or a temporary file: simulate both too.
    with open(manifest, "ab") as fh:
        fh.write(b'{"index": 399, "files": {"annot')
    stale = run / "annotations/00000/.000000398.json.abc.tmp"
    stale.write_text("{partial")
    # Without --resume the directory is refused.
    with pytest.raises(HandRigError, match="pass --resume"):
        generate(run, count=count, seed=5, config=parse_config({}))
    res = generate(run, count=count, seed=5, config=parse_config({}), resume=True)
    assert res["finished_before"] == killed_at and res["remaining"] == 0
    generate(ref, count=count, seed=5, config=parse_config({}))
    assert _tree(run) == _tree(ref)
    assert _manifest_indices(run) == list(range(count))
    assert not stale.exists()


def test_readers_see_each_sample_once_when_the_manifest_has_more_lines(tmp_path, capsys):
    """A kill while appending, then --resume, leaves a line cut short (terminated on resume)
    before the redone sample's line; a sample may also be recorded twice. read_manifest,
    iter_annotations and both exports see each sample once, as after a clean run."""
    from hand_rig.cli import main
    from hand_rig.core.dataset.export import iter_annotations

    ref, run = tmp_path / "ref", tmp_path / "run"
    generate(ref, count=6, seed=4, config=CFG)
    generate(run, count=6, seed=4, config=CFG, limit=4)
    manifest = run / layout.MANIFEST
    lines = manifest.read_bytes().splitlines(keepends=True)
    with open(manifest, "ab") as fh:
        fh.write(b'{"index":4,"files":{"annot')  # killed mid-line
    generate(run, count=6, seed=4, config=CFG, resume=True)
    with open(manifest, "ab") as fh:
        fh.write(lines[2])  # sample 2 recorded a second time
    assert manifest.read_bytes().count(b"\n") == 8  # for 6 samples
    assert sorted(layout.read_manifest(run)) == list(range(6))
    assert [i for i, _ in iter_annotations(run)] == list(range(6))
    assert [a for _, a in iter_annotations(run)] == [a for _, a in iter_annotations(ref)]
    for d in (ref, run):
        assert main(["dataset", "--out", str(d), "--export", "coco",
                     "--export-to", str(d / "coco.json")]) == 0
        assert main(["dataset", "--out", str(d), "--export", "freihand",
                     "--export-to", str(d / "fh")]) == 0
    capsys.readouterr()
    assert (run / "coco.json").read_bytes() == (ref / "coco.json").read_bytes()
    names = sorted(p.relative_to(ref / "fh") for p in (ref / "fh").rglob("*") if p.is_file())
    assert any(n.name == "training_K.json" for n in names)
    assert names == sorted(p.relative_to(run / "fh") for p in (run / "fh").rglob("*")
                           if p.is_file())
    for name in names:
        assert (run / "fh" / name).read_bytes() == (ref / "fh" / name).read_bytes(), name


def test_resume_redoes_a_sample_whose_annotation_changed(tmp_path):
    generate(tmp_path, count=4, seed=1, config=CFG)
    target = tmp_path / "annotations/00000/000000002.json"
    good = target.read_bytes()
    target.write_text("{}")
    res = generate(tmp_path, count=4, seed=1, config=CFG, resume=True)
    assert res["written"] == 1 and target.read_bytes() == good


def test_limit_stops_early_and_the_rest_stays_to_do(tmp_path):
    res = generate(tmp_path, count=6, seed=1, config=CFG, limit=2)
    assert (res["written"], res["remaining"]) == (2, 4)
    res = generate(tmp_path, count=6, seed=1, config=CFG, resume=True)
    assert (res["written"], res["remaining"]) == (4, 0)


# -- bad input -------------------------------------------------------------------------------
def test_resume_into_another_run_is_refused(tmp_path):
    generate(tmp_path, count=3, seed=1, config=CFG)
    with pytest.raises(HandRigError, match=r"another run \(seed 1, this run 2\)"):
        generate(tmp_path, count=3, seed=2, config=CFG, resume=True)
    other = parse_config({"render": {"resolution": [65, 48]}})
    with pytest.raises(HandRigError, match="another run \\(config_hash"):
        generate(tmp_path, count=3, seed=1, config=other, resume=True)


def test_unwritable_output_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(HandRigError, match="cannot create the output directory"):
        generate(blocker / "out", count=2, seed=0, config=CFG)


def test_full_output_directory_is_refused_before_any_file(tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(layout.shutil, "disk_usage", lambda p: usage(10**9, 10**9, 1000))
    out = tmp_path / "out"
    with pytest.raises(HandRigError, match=r"output directory is full: 0\.0 MB free"):
        generate(out, count=50, seed=0, config=CFG)
    assert list(out.iterdir()) == []
    assert shutil is not None


@pytest.mark.parametrize("count, seed, msg", [(-1, 0, "--count"), (2, -3, "--seed"),
                                              (2.5, 0, "--count"), (True, 0, "--count")])
def test_bad_count_or_seed(count, seed, msg):
    with pytest.raises(HandRigError, match=rf"{msg}: expected an integer"):
        check_count_seed(count, seed)


@pytest.mark.parametrize("doc, msg", [
    ({"camra": {}}, r"config: unknown field 'camra'"),
    ({"model": 5}, r"model: expected a model file path or null; got 5"),
    ({"skin": {"tones": []}}, r"skin\.tones: expected a non-empty list of \[r, g, b\]"),
    ({"skin": {"tones": [[0.5, 0.4]]}}, r"skin\.tones\[0\]: expected \[r, g, b\] in 0\.\.1"),
    ({"render": {"resolution": 256}}, r"render\.resolution: expected \[width, height\]"),
    ({"render": {"engine": 3}}, r"render\.engine: expected one of"),
    ({"render": {"passes": "image"}}, r"render\.passes: expected a list of pass names"),
    ({"posture": {"pins": [0.5, 2]}}, r"posture\.pins: expected integer pin counts"),
    ({"posture": {"use_limits": 1}}, r"posture\.use_limits: expected true or false; got 1"),
    ({"background": {"min": [0.5, 0, 0], "max": [0.2, 1, 1]}},
     r"background\.min\[0\]: min 0\.5 is above max 0\.2"),
    ({"render": {"resolution": [-4, 4]}}, r"render\.resolution\[0\]: must be between 1"),
    ({"render": {"engine": "POVRAY"}}, r"render\.engine: unknown engine 'POVRAY'"),
    ({"render": {"passes": ["image", "normals"]}}, r"render\.passes\[1\]: unknown pass"),
    ({"render": {"samples": "many"}}, r"render\.samples: expected an integer"),
    ({"sides": ["X"]}, r"sides\[0\]: expected 'R' or 'L'"),
    ({"hand_scale": [1.2, 0.9]}, r"hand_scale: range minimum 1\.2 is above"),
    ({"posture": {"pins": [0, 30]}}, r"posture\.pins\[1\]: must be between 0 and 25"),
    ({"posture": {"grip": "open"}}, r"posture\.grip: expected a number or a range"),
    ({"camera": {"lens_mm": [0, 50]}}, r"camera\.lens_mm\[0\]: must be between 1"),
    ({"skin": {"tones": [[1, 2, 0]]}}, r"skin\.tones\[0\]\[1\]: must be between 0 and 1"),
    ({"background": {"min": [1, 1, 1], "max": [0, 1, 1]}}, r"background\.min\[0\]"),
    ({"format": "other"}, r"format: must be 'hand_rig\.dataset_config'"),
    ({"version": 9}, r"version: unsupported version 9"),
])
def test_bad_config(doc, msg):
    with pytest.raises(HandRigError, match=msg):
        parse_config(doc)


def test_bad_config_file_names_the_file(tmp_path):
    p = tmp_path / "c.json"
    p.write_text('{"render": {"engine": 3}}')
    with pytest.raises(HandRigError, match=r"c\.json: render\.engine: expected one of"):
        load_config(p)


def test_config_hash_is_canonical():
    a = parse_config({"camera": {"lens_mm": 50}, "sides": ["R"]})
    b = parse_config({"sides": ["R"], "camera": {"lens_mm": [50, 50]}})
    assert config_hash(a) == config_hash(b)
    assert config_hash(a) != config_hash(parse_config({"sides": ["L"]}))
    # Operational settings do not change the samples, nor the hash.
    assert config_hash(parse_config({"recycle_every": 3})) == config_hash(parse_config({}))
    m = PostureModel.default().to_dict()
    assert config_hash(a, m) != config_hash(a)


def test_cli_errors_are_one_line_and_write_nothing(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "hand_rig", "dataset", "--annotations-only",
                        "--count", "3", "--out", str(out), "--shard", "1/1"],
                       env=env, capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip() == ("hand_rig dataset: error: --shard: need N >= 1 and 0 <= I < N "
                                "(I is 0-based); got '1/1'")
    assert not out.exists()
    cfg = tmp_path / "c.json"
    cfg.write_text('{"render": {"resolution": [0, 10]}}')
    r = subprocess.run([sys.executable, "-m", "hand_rig", "dataset", "--count", "3", "--out",
                        str(out), "--config", str(cfg)], env=env, capture_output=True, text=True)
    assert r.returncode == 2 and "render.resolution[0]: must be between 1" in r.stderr
    assert not out.exists()


def test_cli_export_and_missing_arguments(tmp_path, capsys):
    from hand_rig.cli import main

    d = tmp_path / "d"
    assert main(["dataset", "--annotations-only", "--count", "3", "--seed", "4",
                 "--out", str(d)]) == 0
    assert main(["dataset", "--out", str(d), "--export", "coco",
                 "--export-to", str(tmp_path / "c.json")]) == 0
    doc = json.loads((tmp_path / "c.json").read_text())
    assert [im["id"] for im in doc["images"]] == [0, 1, 2]
    assert main(["dataset", "--out", str(d), "--export", "freihand",
                 "--export-to", str(tmp_path / "fh")]) == 0
    assert len(json.loads((tmp_path / "fh/training_xyz.json").read_text())) == 3
    capsys.readouterr()
    assert main(["dataset", "--out", str(d), "--export", "coco"]) == 2
    assert "--export-to: --export needs --export-to PATH" in capsys.readouterr().err
    assert main(["dataset", "--out", str(d)]) == 2
    assert "--count: required" in capsys.readouterr().err


def test_a_worker_stops_for_recycling_when_its_memory_grew(tmp_path):
    cfg = parse_config({})
    # Any growth (even none) exceeds -1 MB: the worker stops after its first sample ...
    res = generate(tmp_path, count=5, seed=1, config=cfg, max_rss_growth_mb=-1.0)
    assert res["written"] == 1 and res["remaining"] == 4
    # ... and a resumed one carries on where it stopped.
    res = generate(tmp_path, count=5, seed=1, config=cfg, resume=True)
    assert res["finished_before"] == 1 and res["written"] == 4 and res["remaining"] == 0
