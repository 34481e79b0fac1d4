"""Before/after of the contact batch in one process: a base checkout against this tree.

Usage: ``python bench/ab_contact_batch.py BASE_CHECKOUT N ROUNDS`` (e.g. a ``git worktree`` of
main). Both trees' ``hand_rig`` are loaded side by side (the base one as ``hand_rig_base``);
the rounds alternate base / this tree (minimum of each) on the benchmark's inputs (the
sampler's torques, seed 11, no pins; capsules fitted to the sample skin). Not a
``bench_*`` module: ``make bench`` does not run it.
"""
import importlib
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

base_root, n, rounds = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])


def load(name, root):
    pkg = root / "hand_rig"
    spec = importlib.util.spec_from_file_location(name, pkg / "__init__.py",
                                                  submodule_search_locations=[str(pkg)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def proxies(pkg, name):
    build_skin = importlib.import_module(f"{name}.core.skin.pipeline").build_skin
    fit = importlib.import_module(f"{name}.core.contact").fit_proxies
    scans = Path(__file__).resolve().parent.parent / "samples" / "scans"
    res = build_skin(scans / "palmar.npz", scans / "dorsal.npz", scans / "skeleton.json")
    return fit(res.skeleton, vertices=res.mesh.vertices, labels=res.mesh.labels)


import hand_rig  # noqa: E402  (the branch, this tree)

base = load("hand_rig_base", base_root)
core = importlib.import_module("hand_rig.core")
config = importlib.import_module("hand_rig.core.dataset.config")
sampler = importlib.import_module("hand_rig.core.dataset.sampler")
big = sampler.Sampler(config.parse_config({"posture": {"avoid_contact": False, "pins": [0, 0]}}),
                      core.PostureModel.default())
tau = np.array([big.draw(11, i).torques for i in range(n)])
pkgs = {"base": (base, "hand_rig_base"), "branch": (hand_rig, "hand_rig")}
setups = {}
for key, (pkg, name) in pkgs.items():
    core = importlib.import_module(f"{name}.core")
    model = core.PostureModel.default()
    px = proxies(pkg, name)
    model.solve_batch(tau[:200], avoid_contact=px)
    setups[key] = (model, px)
times = {k: [] for k in setups}
plain = []
out = {}
for _ in range(rounds):
    for key, (model, px) in setups.items():
        t0 = time.perf_counter()
        out[key] = model.solve_batch(tau, avoid_contact=px).angles_deg
        times[key].append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    setups["branch"][0].solve_batch(tau)
    plain.append(time.perf_counter() - t0)
for k, v in times.items():
    print(f"{k}: {n / min(v):.0f} postures/s (rounds {[round(n / t) for t in v]})")
print(f"without contact: {n / min(plain):.0f} postures/s")
print(f"after / before: {min(times['base']) / min(times['branch']):.2f}x")
d = np.abs(out["base"] - out["branch"]).max(axis=1)
print(f"largest difference {d.max():.3g} deg; rows > 1e-6 deg: {(d > 1e-6).sum()} of {n}")
