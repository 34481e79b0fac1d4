"""Capture input: joint-angle CSV, marker CSV (3-D and 2-D), unit checks."""

import numpy as np
import pytest

from hand_rig.core import DOF_NAMES, POINT_NAMES, HandRigError, Skeleton, joint_positions
from hand_rig.core.capture import (
    Capture,
    angles_from_markers,
    check_units,
    flexion_from_markers_2d,
    read_angles_csv,
    read_capture,
    read_markers_csv,
)
from hand_rig.core.capture_gen import markers_csv
from hand_rig.core.model import PostureModel

IDX = {n: i for i, n in enumerate(DOF_NAMES)}


def _write(tmp_path, text, name="cap.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _random_poses(n, seed, scale=0.8):
    m = PostureModel.default()
    rng = np.random.default_rng(seed)
    return rng.uniform(m.min_deg * scale, m.max_deg * scale, size=(n, 25))


# -- joint-angle CSV ------------------------------------------------------------------
def test_angles_csv_columns_any_order_subset_and_meta(tmp_path):
    p = _write(tmp_path, "# a comment\nindex.pip.flex,frame,index.mcp.flex,cycle\n"
                         "10.5,3,20,0\n,4,30,0\n12,5,nan,1\n")
    cap = read_angles_csv(p)
    assert cap.n_frames == 3
    assert cap.frame.tolist() == [3, 4, 5]
    assert cap.cycle.tolist() == [0, 0, 1]
    a = cap.angles_deg
    assert a[0, IDX["index.pip.flex"]] == 10.5 and a[0, IDX["index.mcp.flex"]] == 20
    assert np.isnan(a[1, IDX["index.pip.flex"]]) and np.isnan(a[2, IDX["index.mcp.flex"]])
    assert cap.present.sum() == 2 and np.isnan(a[:, IDX["thumb.ip.flex"]]).all()


def test_angles_csv_round_trip_through_to_csv_text(tmp_path):
    q = _random_poses(7, 1)
    q[2, 5] = np.nan
    cap = Capture("x", q, cycle=np.arange(7) // 3)
    back = read_angles_csv(_write(tmp_path, cap.to_csv_text()))
    np.testing.assert_allclose(back.angles_deg, q, atol=6e-4)
    assert back.cycle.tolist() == cap.cycle.tolist()


def test_empty_rows_are_dropped_with_a_warning(tmp_path):
    p = _write(tmp_path, "frame,index.mcp.flex,index.pip.flex\n0,10,20\n1,,\n2,30,40\n")
    cap = read_angles_csv(p)
    assert cap.n_frames == 2 and cap.frame.tolist() == [0, 2]
    assert "1 row(s) without any angle dropped" in cap.warnings[0]


@pytest.mark.parametrize("text, match", [
    ("index.mcp.flex,index.mcp.twist\n1,2\n", r"header: unknown column 'index.mcp.twist'"),
    ("index.mcp.x,index.mcp.y\n1,2\n", r"looks like a marker CSV"),
    ("index.mcp.flex,index.pip.flex\n1,abc\n", r"cap.csv:2: index.pip.flex: expected a number"),
    ("index.mcp.flex,index.pip.flex\n1,inf\n", r"expected a finite number"),
    ("index.mcp.flex,index.pip.flex\n1,2,3\n", r"cap.csv:2: expected 2 values; got 3"),
    ("index.mcp.flex,index.mcp.flex\n1,2\n", r"column 'index.mcp.flex' appears twice"),
    ("index.mcp.flex\n", r"header but no data rows"),
    ("# only a comment\n", r"no header row"),
    ("frame,cycle\n1,0\n", r"no DOF column"),
    ("index.mcp.flex,cycle\n1,0.5\n", r"cycle: cycle numbers must be integers"),
    ("index.mcp.flex,frame\n1,\n", r"frame: missing value in row 1"),
    ("index.mcp.flex\n\n", r"header but no data rows"),
    ("index.mcp.flex,index.pip.flex\n,\n", r"no row holds an angle"),
])
def test_angles_csv_errors(tmp_path, text, match):
    with pytest.raises(HandRigError, match=match):
        read_angles_csv(_write(tmp_path, text))


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(HandRigError, match=r"nope.csv: cannot read file"):
        read_angles_csv(tmp_path / "nope.csv")


def test_radians_by_mistake_are_refused_and_can_be_converted(tmp_path):
    q = np.deg2rad(_random_poses(20, 2, scale=0.5))
    text = Capture("r", q).to_csv_text()
    p = _write(tmp_path, text)
    with pytest.raises(HandRigError, match=r"cap.csv: angles look like radians.*--unit rad"):
        read_angles_csv(p)
    deg = read_angles_csv(p, unit="rad").angles_deg
    np.testing.assert_allclose(deg, np.rad2deg(q), atol=0.06)
    auto = read_angles_csv(p, unit="auto")
    np.testing.assert_allclose(auto.angles_deg, deg)
    assert "converted from radians" in auto.warnings[-1]


def test_unit_check_keeps_degrees_of_a_hand_that_barely_moves():
    still = np.full((10, 3), 2.0)
    still[:, 0] += np.linspace(0, 0.1, 10)
    out, converted = check_units(still, "x")
    assert not converted and out is still
    with pytest.raises(HandRigError, match=r"unit must be 'deg', 'rad' or 'auto'"):
        check_units(still, "x", unit="grad")


def test_bvh_in_the_core_says_it_needs_blender(tmp_path):
    p = _write(tmp_path, "HIERARCHY\n", name="a.bvh")
    with pytest.raises(HandRigError, match=r"a.bvh: BVH files are read with Blender"):
        read_capture(p)


def test_infinite_angles_in_a_capture_are_refused():
    a = np.zeros((2, 25))
    a[1, 3] = np.inf
    with pytest.raises(HandRigError, match=r"x: thumb.mcp.abd: angle is infinite in row 1"):
        Capture("x", a)
    with pytest.raises(HandRigError, match=r"expected angles of shape \(N, 25\)"):
        Capture("x", np.zeros((2, 24)))


# -- 3-D markers ----------------------------------------------------------------------
@pytest.mark.parametrize("side", ["R", "L"])
def test_3d_markers_give_back_every_angle_exactly(side):
    skel = Skeleton.default(side)
    q = _random_poses(40, 3)
    rng = np.random.default_rng(4)
    pose = np.zeros((40, 31))
    pose[:, 6:] = q
    pose[:, 3:6] = rng.uniform(-60, 60, (40, 3))  # the palm anywhere, any orientation
    pose[:, :3] = rng.normal(size=(40, 3))
    pts = joint_positions(skel, pose) * 1000.0  # millimetres: angles are scale free
    np.testing.assert_allclose(angles_from_markers(pts, skel), q, atol=1e-8)


def test_3d_markers_missing_carpus_marker_is_filled_and_missing_finger_is_nan():
    skel = Skeleton.default("R")
    q = _random_poses(5, 5)
    pts = joint_positions(skel, q)
    pts[:, POINT_NAMES.index("ring.hm")] = np.nan  # rigid on the palm: recovered
    pts[:, POINT_NAMES.index("index.dip")] = np.nan  # PIP and DIP of the index unknown
    out = angles_from_markers(pts, skel)
    lost = [IDX["index.pip.flex"], IDX["index.dip.flex"]]
    assert np.isnan(out[:, lost]).all()
    keep = [k for k in range(25) if k not in lost]
    np.testing.assert_allclose(out[:, keep], q[:, keep], atol=1e-8)


def test_3d_markers_need_three_carpus_markers():
    pts = np.full((2, 25, 3), np.nan)
    pts[:, POINT_NAMES.index("index.pip")] = 1.0
    with pytest.raises(HandRigError, match=r"m.csv: need at least 3 of the carpus markers"):
        angles_from_markers(pts, Skeleton.default(), where="m.csv")
    with pytest.raises(HandRigError, match=r"expected markers of shape \(N, 25, 3\)"):
        angles_from_markers(np.zeros((2, 24, 3)), Skeleton.default())


def test_marker_csv_3d_round_trip(tmp_path):
    skel = Skeleton.default("R")
    q = _random_poses(6, 6)
    pts = joint_positions(skel, q)
    p = _write(tmp_path, markers_csv(pts, np.zeros(6, int), "markers"), "m.csv")
    cap = read_capture(p)
    np.testing.assert_allclose(cap.angles_deg, q, atol=1e-3)


def test_marker_csv_2d_side_view_measures_flexion_like_the_paper(tmp_path):
    skel = Skeleton.default("R")
    q = np.zeros((8, 25))
    for f in ("index", "middle", "ring", "little"):
        q[:, IDX[f"{f}.mcp.flex"]] = np.linspace(-10, 80, 8)
        q[:, IDX[f"{f}.pip.flex"]] = np.linspace(0, 100, 8)
        q[:, IDX[f"{f}.dip.flex"]] = np.linspace(0, 70, 8)
    pts = joint_positions(skel, q)[:, :, 1:]  # radial side view: model Y and Z
    p = _write(tmp_path, markers_csv(pts, np.zeros(8, int), dims="xy"), "m2.csv")
    cap = read_markers_csv(p)
    a = cap.angles_deg
    middle = [IDX[n] for n in ("middle.mcp.flex", "middle.pip.flex", "middle.dip.flex")]
    np.testing.assert_allclose(a[:, middle], q[:, middle], atol=1e-3)  # in the view plane
    fingers = [IDX[f"{f}.{j}.flex"] for f in ("index", "ring", "little")
               for j in ("mcp", "pip", "dip")]
    assert np.abs(a[:, fingers] - q[:, fingers]).max() < 3.0  # oblique fingers: projection
    assert np.isnan(a[:, IDX["index.mcp.abd"]]).all()  # a side view sees no abduction


def test_2d_flexion_sense_is_chosen_so_flexion_is_positive():
    skel = Skeleton.default("R")
    q = np.zeros((4, 25))
    q[:, IDX["middle.pip.flex"]] = [0, 30, 60, 90]
    pts = joint_positions(skel, q)[:, :, 1:]
    mirrored = pts * np.array([-1.0, 1.0])  # the view from the other side
    for view in (pts, mirrored):
        out = flexion_from_markers_2d(view)
        np.testing.assert_allclose(out[:, IDX["middle.pip.flex"]], [0, 30, 60, 90], atol=1e-9)


@pytest.mark.parametrize("text, match", [
    ("index.pip.x,index.pip.y,index.pip.zz\n1,2,3\n", r"unknown column 'index.pip.zz'"),
    ("index.knuckle.x,index.knuckle.y\n1,2\n", r"unknown column 'index.knuckle.x'"),
    ("index.pip.x,index.pip.y,index.pip.z,index.dip.x,index.dip.y\n1,2,3,4,5\n",
     r"index.dip: some markers have a .z column and some do not"),
    ("index.pip.x,frame\n1,0\n", r"header: missing column index.pip.y"),
    ("frame\n1\n", r"no marker column"),
    ("index.pip.x,index.pip.y\n1,2\n", r"no joint has its three markers"),
])
def test_marker_csv_errors(tmp_path, text, match):
    with pytest.raises(HandRigError, match=match):
        read_markers_csv(_write(tmp_path, text, "m.csv"))
