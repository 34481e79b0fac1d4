"""Posture model files: default, round trip, and every malformed input."""

import copy
import json

import numpy as np
import pytest

from hand_rig.core import DOF_NAMES, HandRigError, PostureModel
from hand_rig.core.jsonio import MAX_JSON_BYTES


@pytest.fixture(scope="module")
def doc():
    return PostureModel.default().to_dict()


def test_default_model_covers_every_dof_with_sourced_rules(doc):
    assert [d["name"] for d in doc["dofs"]] == list(DOF_NAMES)
    assert len(doc["constraints"]) >= 15
    assert all(c["source"] for c in doc["constraints"])
    m = PostureModel.default()
    assert m.dof_names == DOF_NAMES
    # H = K + A^T W A is symmetric positive definite.
    h = m.hessian()
    np.testing.assert_allclose(h, h.T)
    assert np.linalg.eigvalsh(h).min() > 0


def test_zero_input_gives_a_slightly_flexed_rest(doc):
    a = PostureModel.default().solve().angles_deg
    for f in ("index", "middle", "ring", "little"):
        assert 3 < a[f"{f}.mcp.flex"] < 30
        assert 0 < a[f"{f}.pip.flex"] < a[f"{f}.mcp.flex"]
        assert 0 < a[f"{f}.dip.flex"] < a[f"{f}.pip.flex"]
    # a resting cascade: each finger a little more flexed than its radial neighbour
    mcp = [a[f"{f}.mcp.flex"] for f in ("index", "middle", "ring", "little")]
    assert mcp == sorted(mcp)


def test_json_round_trip(tmp_path, doc):
    p = tmp_path / "m.json"
    PostureModel.default().to_json(p)
    m = PostureModel.from_json(p)
    assert m.to_dict() == doc
    res = m.solve(pins={"index.mcp.flex": 45})
    assert res.angles_deg == PostureModel.default().solve(pins={"index.mcp.flex": 45}).angles_deg


def _bad(doc, fn):
    d = copy.deepcopy(doc)
    fn(d)
    return d


CASES = [
    (lambda d: d.update(format="hand_rig.scan"), r"format: must be 'hand_rig.model'; got 'hand_rig.scan'"),
    (lambda d: d.update(version=2), r"version: must be 1; got 2"),
    (lambda d: d.pop("dofs"), r"dofs: missing or not a list"),
    (lambda d: d["dofs"][3].update(name="index.mcp.twist"), r"dofs\[3\]\.name: unknown DOF 'index.mcp.twist'"),
    (lambda d: d["dofs"][4].update(name="thumb.tm.flex"),
     r"dofs\[4\]\.name: duplicate DOF 'thumb.tm.flex' \(also dofs\[0\]\)"),
    (lambda d: d["dofs"].pop(7), r"dofs: missing DOF 'index.pip.flex'"),
    (lambda d: d["dofs"][2].update(stiffness=0), r"dofs\[2\] \(thumb.mcp.flex\)\.stiffness: must be > 0"),
    (lambda d: d["dofs"][2].update(stiffness=-1.5), r"stiffness: must be > 0 \(a zero or negative spring"),
    (lambda d: d["dofs"][2].update(stiffness="stiff"), r"stiffness: expected a number; got 'stiff'"),
    (lambda d: d["dofs"][2].update(stiffness=True), r"stiffness: expected a number; got True"),
    (lambda d: d["dofs"][5].update(min_deg=100, max_deg=10),
     r"dofs\[5\] \(index.mcp.flex\): min_deg 100 > max_deg 10"),
    (lambda d: d["dofs"][5].update(max_deg=float("inf")), r"max_deg: expected a finite number"),
    (lambda d: d["dofs"][5].pop("min_deg"), r"min_deg: expected a number; got None"),
    (lambda d: d["constraints"][0].update(terms={}), r"constraints\[0\]\.terms: a rule needs at least one term"),
    (lambda d: d["constraints"][1].update(terms={"index.pip.flex": 1, "index.nail.flex": 2}),
     r"constraints\[1\]\.terms: unknown DOF 'index.nail.flex'"),
    (lambda d: d["constraints"][1].update(terms={"index.pip.flex": "1"}),
     r"constraints\[1\]\.terms\.index\.pip\.flex: expected a number"),
    (lambda d: d["constraints"][1].update(terms={"index.pip.flex": 0.0}), r"every coefficient is zero"),
    (lambda d: d["constraints"][2].update(weight=-1), r"constraints\[2\]\.weight: must be >= 0"),
    (lambda d: d["constraints"][2].update(offset_deg=float("nan")), r"offset_deg: expected a finite number"),
    (lambda d: d.update(constraints={"a": 1}), r"constraints: expected a list"),
    (lambda d: d["dofs"].__setitem__(0, "thumb.tm.flex"), r"dofs\[0\]: expected an object"),
]


@pytest.mark.parametrize("mutate, match", CASES)
def test_malformed_model_names_the_field(doc, mutate, match):
    with pytest.raises(HandRigError, match=match):
        PostureModel.from_dict(_bad(doc, mutate))


def test_errors_from_files_name_the_file(tmp_path, doc):
    p = tmp_path / "broken.json"
    p.write_text(json.dumps(_bad(doc, lambda d: d.update(version=3))))
    with pytest.raises(HandRigError, match=r"broken.json: version: must be 1; got 3"):
        PostureModel.from_json(p)


@pytest.mark.parametrize("content, match", [
    ("", r"empty.json: file is empty"),
    ("{not json", r"empty.json: not valid JSON: Expecting property name"),
    ('{"format": NaN}', r"empty.json: NaN is not a valid JSON number"),
    ("[1, 2]", r"empty.json: expected a JSON object; got list"),
])
def test_not_json_empty_or_wrong_type(tmp_path, content, match):
    p = tmp_path / "empty.json"
    p.write_text(content)
    with pytest.raises(HandRigError, match=match):
        PostureModel.from_json(p)


def test_huge_and_missing_files_are_refused(tmp_path):
    p = tmp_path / "huge.json"
    with open(p, "wb") as fh:
        fh.truncate(MAX_JSON_BYTES + 1)  # sparse: no real disk use
    with pytest.raises(HandRigError, match=r"huge.json: file is \d+ bytes; refusing files over"):
        PostureModel.from_json(p)
    with pytest.raises(HandRigError, match=r"nope.json: cannot read file"):
        PostureModel.from_json(tmp_path / "nope.json")


def test_non_finite_values_from_python_are_refused(doc):
    d = _bad(doc, lambda d: d["dofs"][0].update(stiffness=float("nan")))
    with pytest.raises(HandRigError, match=r"dofs\[0\] \(thumb.tm.flex\)\.stiffness: expected a finite"):
        PostureModel.from_dict(d)


def test_atomic_writes_leave_no_temporary_and_use_the_umask(tmp_path):
    import os
    import stat

    from hand_rig.core.jsonio import write_atomic

    p = tmp_path / "out.json"
    write_atomic(p, "{}")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    assert [q.name for q in tmp_path.iterdir()] == ["out.json"]
