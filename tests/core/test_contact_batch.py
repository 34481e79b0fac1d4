"""Contact-aware batches: each row is the single solve's answer, whatever the batch."""

import numpy as np
import pytest

from hand_rig.core import DOF_NAMES, PostureModel
from hand_rig.core.contact import default_proxies, sqp
from hand_rig.core.contact.solve import kinematics
from hand_rig.core.contact.sqp import GAP_TOL_M
from hand_rig.core.dataset.config import parse_config
from hand_rig.core.dataset.sampler import Sampler

MODEL = PostureModel.default()
N = len(DOF_NAMES)
#: Batch and single answers agree to this (degrees) where both converge.
ATOL_DEG = 1e-6


@pytest.fixture(scope="module")
def drawn():
    """300 postures of the default dataset (seed 11): torques, pins (NaN free), proxies."""
    smp = Sampler(parse_config({"posture": {"avoid_contact": False}}), MODEL)
    samples = [smp.draw(11, i) for i in range(300)]
    tau = np.array([s.torques for s in samples])
    pins = np.full((len(samples), N), np.nan)
    for i, s in enumerate(samples):
        for name, v in s.pins.items():
            pins[i, DOF_NAMES.index(name)] = v
    plain = MODEL.solve_batch(tau, pins=pins)
    px = Sampler(parse_config({}), MODEL).proxies("R")
    return samples, tau, pins, px, plain


def test_batch_rows_are_the_single_contact_solve(drawn):
    samples, tau, pins, px, plain = drawn
    kin = kinematics(px)
    batch = MODEL.solve_batch(tau, pins=pins, avoid_contact=px)
    overlap = kin.gaps(plain.angles_deg).min(axis=1) < 0.0
    assert 0.5 < overlap.mean() < 0.95  # most of the dataset is in contact
    assert len({frozenset(s.pins) for s in samples}) > 20  # many pin sets in one batch
    for i, s in enumerate(samples):
        one = MODEL.solve(torques=s.torques, pins=s.pins, avoid_contact=px)
        np.testing.assert_allclose(batch.angles_deg[i], one.angles, rtol=0, atol=ATOL_DEG,
                                   err_msg=f"row {i}")
        if not overlap[i]:  # no overlap: the solve without contact, to the last bit
            np.testing.assert_array_equal(batch.angles_deg[i], plain.angles_deg[i])
    # no proxy overlaps beyond the tolerance, pins held exactly
    assert kin.gaps(batch.angles_deg).min() >= -GAP_TOL_M
    held = ~np.isnan(pins)
    np.testing.assert_array_equal(batch.angles_deg[held], pins[held])


def test_batch_answer_does_not_depend_on_the_batch(drawn):
    _, tau, pins, px, _ = drawn
    full = MODEL.solve_batch(tau, pins=pins, avoid_contact=px).angles_deg
    order = np.random.default_rng(3).permutation(tau.shape[0])
    shuffled = MODEL.solve_batch(tau[order], pins=pins[order], avoid_contact=px).angles_deg
    np.testing.assert_allclose(shuffled, full[order], rtol=0, atol=ATOL_DEG)
    for lo, hi in ((0, 1), (1, 38), (38, 300)):
        part = MODEL.solve_batch(tau[lo:hi], pins=pins[lo:hi], avoid_contact=px).angles_deg
        np.testing.assert_allclose(part, full[lo:hi], rtol=0, atol=ATOL_DEG)
    # one pin set (what the benchmark solves): the same rows alone and in a big batch
    free = np.isnan(pins).all(axis=1)
    big = MODEL.solve_batch(tau[free], avoid_contact=px).angles_deg
    for k in np.flatnonzero(free)[:5]:
        one = MODEL.solve_batch(tau[k:k + 1], avoid_contact=px).angles_deg[0]
        j = int(np.flatnonzero(np.flatnonzero(free) == k)[0])
        np.testing.assert_allclose(one, big[j], rtol=0, atol=ATOL_DEG)


def test_rows_still_moving_after_the_common_steps_go_on_to_the_minimum(monkeypatch, caplog):
    # Found by the property test of test_contact.py: near a kink of a gap the quasi-Newton
    # SQP takes more than MAX_SQP steps; stopped there it was 16 energy units too high.

    pins = {"little.hm.abd": 0.0, "ring.dip.flex": 0.0, "thumb.ip.flex": 61.0,
            "thumb.mcp.abd": 0.0}
    tau = np.zeros(N)
    tau[[0, 2, 5, 7, 8, 9, 15, 16, 17, 19, 21]] = [3, 1, 139, 17, 20, 7, 15, -61, 160, 24, 96]
    kin = kinematics(default_proxies("R"))
    with caplog.at_level("INFO", logger="hand_rig.core.contact.sqp"):
        res = MODEL.solve(torques=tau, pins=pins, avoid_contact=True)
    assert f"needed more than {sqp.MAX_SQP} SQP steps" in caplog.text
    assert "did not converge" not in caplog.text
    assert kin.gaps(res.angles).min() >= -GAP_TOL_M
    caplog.clear()
    monkeypatch.setattr(sqp, "MAX_SQP_LONG", sqp.MAX_SQP)
    with caplog.at_level("INFO", logger="hand_rig.core.contact.sqp"):
        short = MODEL.solve(torques=tau, pins=pins, avoid_contact=True)
    assert f"did not converge in {sqp.MAX_SQP} steps" in caplog.text
    assert short.energy > res.energy + 10.0
