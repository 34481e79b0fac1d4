"""Bad input to the skin pipeline: each a clear HandRigError, no partial output."""

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hand_rig.cli import main
from hand_rig.core.errors import HandRigError
from hand_rig.core.skeleton import Skeleton
from hand_rig.core.skin.io import load_scan, read_markers, save_scan_npz, write_ply
from hand_rig.core.skin.pipeline import build_skin
from hand_rig.core.skin.register import register_markers, remove_platform
from hand_rig.core.skin.section import section

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "samples" / "scans"


@pytest.fixture(scope="module")
def scans():
    return load_scan(SAMPLE / "palmar.npz"), load_scan(SAMPLE / "dorsal.npz")


def _write(tmp_path, name, points, markers, view=None):
    p = tmp_path / name
    save_scan_npz(p, points, markers, view)
    return p


def test_infinite_points(tmp_path, scans):
    pts = scans[0].points.copy()
    pts[3, 4] = [np.inf, 0, 0]
    p = _write(tmp_path, "inf.npz", pts, scans[0].markers)
    with pytest.raises(HandRigError, match=r"inf\.npz: points: 1 points are infinite"):
        load_scan(p)


def test_partial_nan_points(tmp_path, scans):
    pts = scans[0].points.copy()
    pts[0, 0] = [0.0, np.nan, 0.0]
    p = _write(tmp_path, "nan.npz", pts, scans[0].markers)
    with pytest.raises(HandRigError, match="NaN in some coordinates only"):
        load_scan(p)


def test_nan_in_cloud_refused_by_section():
    with pytest.raises(HandRigError, match="cloud: cloud contains NaN"):
        section(np.full((200, 3), np.nan), Skeleton.default())


def test_no_points_above_platform():
    xy = np.random.default_rng(0).uniform(0, 0.2, (5000, 2))
    flat = np.column_stack([xy, np.random.default_rng(1).normal(0, 2e-4, 5000)])
    with pytest.raises(HandRigError, match="flat.npz: no points above the platform"):
        remove_platform(flat, where="flat.npz")


def test_platform_threshold_override_checked(scans):
    with pytest.raises(HandRigError, match="platform_threshold_m: must be between 0 and 0.1"):
        remove_platform(scans[0].cloud, threshold_m=0.5)
    lo = remove_platform(scans[0].cloud, threshold_m=0.0005)
    hi = remove_platform(scans[0].cloud, threshold_m=0.005)
    assert len(lo.points) > len(hi.points)
    # The estimated threshold comes from the measured noise (~0.2 mm in the sample).
    est = remove_platform(scans[0].cloud)
    assert 0.15e-3 < est.noise_m < 0.25e-3 and est.threshold_m >= 1e-3


def test_mismatched_marker_counts(scans):
    pal, dor = scans
    with pytest.raises(HandRigError, match="palmar scan has 9 markers, dorsal scan 8"):
        register_markers(dor.markers[:8], pal.markers)


def test_duplicate_markers(scans):
    pal, dor = scans
    m = pal.markers.copy()
    m[4] = m[2] + 1e-4
    with pytest.raises(HandRigError, match=r"markers 2 and 4 of the palmar scan are 0\.\d+ mm apart \(duplicate\)"):
        register_markers(dor.markers, m)


def test_collinear_markers():
    line = np.outer(np.arange(5), [0.01, 0.02, 0.0])
    with pytest.raises(HandRigError, match="markers: the palmar markers are collinear"):
        register_markers(line + [0.1, 0, 0], line)


def test_too_few_markers(scans):
    pal, dor = scans
    m = pal.markers.copy()
    m[2:] = np.nan
    with pytest.raises(HandRigError, match="only 2 markers are seen in both scans"):
        register_markers(dor.markers, m)


def test_residual_above_tolerance(scans):
    pal, dor = scans
    m = dor.markers.copy()
    m[[1, 5]] = m[[5, 1]]  # two markers swapped in one file
    with pytest.raises(HandRigError, match="residual .* exceeds the tolerance 2.00 mm"):
        register_markers(m, pal.markers)


def test_swapped_files_by_view():
    with pytest.raises(HandRigError, match="palmar and dorsal files swapped"):
        build_skin(SAMPLE / "dorsal.npz", SAMPLE / "palmar.npz", SAMPLE / "skeleton.json")


def test_swapped_files_without_view(tmp_path, scans):
    pal, dor = scans
    a = _write(tmp_path, "a.npz", dor.points, dor.markers)  # no view stored
    b = _write(tmp_path, "b.npz", pal.points, pal.markers)
    with pytest.raises(HandRigError, match="outside the scan .* swapped"):
        build_skin(a, b, SAMPLE / "skeleton.json")


def test_palm_normal_away_from_palmar_scanner(tmp_path):
    data = json.loads((SAMPLE / "skeleton.json").read_text())
    data["palm_normal"] = [-c for c in data["palm_normal"]]
    p = tmp_path / "flipped.json"
    p.write_text(json.dumps(data))
    with pytest.raises(HandRigError, match="palm_normal: .*points away from the palmar"):
        build_skin(SAMPLE / "palmar.npz", SAMPLE / "dorsal.npz", p)


def test_skeleton_outside_scan(tmp_path):
    data = json.loads((SAMPLE / "skeleton.json").read_text())
    data["joints"] = {k: [v[0] + 0.3, v[1], v[2]] for k, v in data["joints"].items()}
    p = tmp_path / "moved.json"
    p.write_text(json.dumps(data))
    with pytest.raises(HandRigError, match=r"joints\.\w+.*outside the scan"):
        build_skin(SAMPLE / "palmar.npz", SAMPLE / "dorsal.npz", p)


def test_truncated_npz(tmp_path):
    p = tmp_path / "cut.npz"
    p.write_bytes((SAMPLE / "palmar.npz").read_bytes()[:5000])
    with pytest.raises(HandRigError, match="cut.npz: corrupt or truncated NPZ"):
        load_scan(p)


def test_corrupt_npz(tmp_path):
    p = tmp_path / "junk.npz"
    p.write_bytes(b"PK\x03\x04" + b"\x00" * 300)
    with pytest.raises(HandRigError, match="junk.npz: corrupt or truncated NPZ"):
        load_scan(p)


def test_pickled_npz_refused(tmp_path):
    p = tmp_path / "pickled.npz"
    np.savez(p, points=np.array([{"x": 1}], dtype=object), markers=np.zeros((9, 3)))
    with pytest.raises(HandRigError, match="pickled .* refusing to unpickle"):
        load_scan(p)


def test_npz_missing_arrays(tmp_path):
    p = tmp_path / "nomarkers.npz"
    np.savez(p, points=np.zeros((4, 4, 3)))
    with pytest.raises(HandRigError, match="expected arrays 'points' and 'markers'"):
        load_scan(p)


def test_wrong_units_is_an_error(scans):
    with pytest.raises(HandRigError, match=r"extent is 0\.000.* units='mm'.*wrong units"):
        load_scan(SAMPLE / "palmar.npz", units="mm")
    with pytest.raises(HandRigError, match="units: must be 'm' or 'mm'"):
        load_scan(SAMPLE / "palmar.npz", units="cm")


def test_mm_file_read_as_metres(tmp_path, scans):
    p = _write(tmp_path, "mm.npz", scans[0].points * 1e3, scans[0].markers * 1e3)
    with pytest.raises(HandRigError, match=r"extent is 2\d\d\.\d m with units='m'"):
        load_scan(p)
    assert load_scan(p, units="mm").cloud.shape == scans[0].cloud.shape


def test_truncated_binary_ply(tmp_path, scans):
    p = tmp_path / "cut.ply"
    write_ply(p, scans[0].cloud)
    p.write_bytes(p.read_bytes()[:-100])
    with pytest.raises(HandRigError, match="cut.ply: truncated: .* vertices need"):
        load_scan(p, markers_path=SAMPLE / "skeleton.json")


def test_truncated_ascii_ply(tmp_path, scans):
    p = tmp_path / "cut.ply"
    write_ply(p, scans[0].cloud[:500], binary=False)
    p.write_text("\n".join(p.read_text().splitlines()[:300]))
    with pytest.raises(HandRigError, match="truncated: header says 500 vertices"):
        load_scan(p)


def test_not_a_ply(tmp_path):
    p = tmp_path / "x.ply"
    p.write_text("hello")
    with pytest.raises(HandRigError, match="not a PLY file"):
        load_scan(p)


def test_bad_markers_json(tmp_path):
    p = tmp_path / "m.json"
    p.write_text(json.dumps({"markers": [[0, 0, 0], [1, "a", 2]]}))
    with pytest.raises(HandRigError, match=r"markers\[1\]: expected \[x, y, z\]"):
        read_markers(p)


def test_bad_section_options(scans):
    cloud = np.random.default_rng(0).normal(size=(500, 3)) * 0.05
    sk = Skeleton.default()
    with pytest.raises(HandRigError, match="sections: must be an integer"):
        section(cloud, sk, sections=2)
    with pytest.raises(HandRigError, match="ring: must be an integer between 8"):
        section(cloud, sk, ring=3)
    with pytest.raises(HandRigError, match="mode: must be 'paper' or 'perpendicular'"):
        section(cloud, sk, mode="x")
    for bad in (0, 2, 2.5, True):
        with pytest.raises(HandRigError, match=r"min_points: must be an integer >= 3"):
            section(cloud, sk, min_points=bad)
    with pytest.raises(HandRigError, match=r"cloud: expected at least 100 points"):
        section(cloud[:50], sk)


def test_cli_error_leaves_no_output(tmp_path, capsys):
    out = tmp_path / "skin.ply"
    rc = main(["skin", "--palmar", str(SAMPLE / "dorsal.npz"), "--dorsal",
               str(SAMPLE / "palmar.npz"), "--skeleton", str(SAMPLE / "skeleton.json"),
               "--out", str(out)])
    assert rc == 2
    assert "swapped" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_cli_bad_output_format(tmp_path, capsys):
    rc = main(["skin", "--palmar", "a.npz", "--dorsal", "b.npz", "--skeleton", "s.json",
               "--out", str(tmp_path / "x.stl")])
    assert rc == 2
    assert "--out: unknown output format '.stl'" in capsys.readouterr().err


def test_zip_that_is_not_npz(tmp_path):
    p = tmp_path / "z.npz"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("points.npy", b"not an npy")
        z.writestr("markers.npy", b"nope")
    with pytest.raises(HandRigError, match="z.npz: "):
        load_scan(p)
