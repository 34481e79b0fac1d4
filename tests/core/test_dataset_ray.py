"""The Ray backend against a local Ray head on 127.0.0.1: same annotations as one process."""

import importlib.util

import pytest

from hand_rig.core.dataset import generate, parse_config

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                                reason="ray is not installed (optional extra: "
                                       "pip install 'ray>=2.40')")


@pytest.fixture(scope="module")
def ray_local():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
             log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_tasks_write_the_single_process_annotations(tmp_path, ray_local):
    from hand_rig.render import ray_backend

    cfg = parse_config({"render": {"resolution": [64, 64]}})
    res = ray_backend.run(tmp_path / "ray", count=23, seed=8, config=cfg, annotations_only=True,
                          chunk_size=4)
    assert res["remaining"] == 0 and res["written"] == 23 and res["tasks"] == 6
    generate(tmp_path / "one", count=23, seed=8, config=cfg)
    for d in ("ray", "one"):
        assert (tmp_path / d / "manifest.jsonl").read_text().count("\n") == 23
    ann = sorted(p.relative_to(tmp_path / "one") for p in (tmp_path / "one").rglob("*.json"))
    assert len(ann) == 24
    for rel in ann:
        assert (tmp_path / "ray" / rel).read_bytes() == (tmp_path / "one" / rel).read_bytes()
    # A second call resumes: nothing left to do, nothing rewritten.
    again = ray_backend.run(tmp_path / "ray", count=23, seed=8, config=cfg,
                            annotations_only=True, resume=True)
    assert again["written"] == 0 and again["tasks"] == 0


def test_ray_shard_and_errors(tmp_path, ray_local):
    from hand_rig.core.errors import HandRigError
    from hand_rig.render import ray_backend

    cfg = parse_config({})
    res = ray_backend.run(tmp_path, count=10, seed=1, config=cfg, shard=(1, 2),
                          annotations_only=True)
    assert res["written"] == 5
    with pytest.raises(HandRigError, match="pass --resume"):
        ray_backend.run(tmp_path, count=10, seed=1, config=cfg, annotations_only=True)
