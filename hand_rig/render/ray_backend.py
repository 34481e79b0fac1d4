"""The Ray backend of ``python -m hand_rig dataset --ray [ADDRESS]`` (optional extra).

The driver validates the run and the output directory, lists the shard's unfinished
samples and submits them as tasks of contiguous index ranges. Every task runs the
same :func:`~hand_rig.core.dataset.runner.generate` as a single process, with the
same per-sample seeds, into the shared output directory (atomic files, one
``manifest.jsonl``), so the annotations equal a single-process run's. A Ray worker
process keeps its Blender scene between tasks (built once per process).

Without an address a local Ray instance is started on 127.0.0.1 (no dashboard).
Install Ray with ``pip install "ray>=2.40"`` (see docs/pipelines.md).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from ..core.dataset import layout
from ..core.dataset.progress import Progress
from ..core.errors import HandRigError

log = logging.getLogger(__name__)

_WORKER = {}


def _ray():
    try:
        import ray
    except ImportError:
        raise HandRigError("Ray is not installed; install the optional extra with "
                           "pip install \"ray>=2.40\"", where="--ray") from None
    return ray


def _renderer(config, blend, annotations_only):
    """The renderer of this worker process, built on first use (None: annotations only)."""
    if annotations_only:
        return None
    from ..core.dataset.config import config_hash

    key = (config_hash(config), blend)
    if _WORKER.get("key") != key:
        from ..core.dataset.runner import load_model
        from .dataset import DatasetRenderer

        _WORKER["renderer"] = DatasetRenderer(config, load_model(config), blend=blend)
        _WORKER["key"] = key
    return _WORKER["renderer"]


def run_task(out_dir, count, seed, config, indices, blend=None, annotations_only=False):
    """Write the given samples (the body of one Ray task; also callable directly).

    Parameters
    ----------
    out_dir : str
    count, seed : int
    config : dict
    indices : list of int
    blend : str, optional
    annotations_only : bool

    Returns
    -------
    dict
        ``written`` and the worker's ``pid``.
    """
    from ..core.dataset.runner import generate

    res = generate(out_dir, count=count, seed=seed, config=config, indices=indices, resume=True,
                   renderer=_renderer(config, blend, annotations_only))
    return {"written": res["written"], "pid": os.getpid()}


def chunks(indices, size):
    """Split a sorted index list into lists of at most ``size`` consecutive entries."""
    return [indices[i:i + size] for i in range(0, len(indices), size)]


def run(out_dir, *, count, seed, config, shard=(0, 1), resume=False, address="local",
        blend=None, annotations_only=False, progress_stream=None, chunk_size=None,
        num_cpus=None):
    """Generate one shard of a dataset with Ray tasks.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Output directory, visible to every Ray node (shared file system).
    count, seed, config, shard, resume
        As for :func:`~hand_rig.core.dataset.runner.generate`.
    address : str
        Ray cluster address, or ``"local"`` to start a local instance on 127.0.0.1.
    blend : str, optional
        Render the hand_rig armature(s) of this .blend.
    annotations_only : bool
        Write annotations without rendering.
    progress_stream : file-like, optional
    chunk_size : int, optional
        Samples per task (default: about four tasks per CPU).
    num_cpus : int, optional
        CPUs of a local instance (default: all).

    Returns
    -------
    dict
        ``written``, ``remaining``, ``tasks``, ``workers`` (distinct worker pids).
    """
    from ..core.dataset.runner import generate

    ray = _ray()
    out = os.path.abspath(os.fspath(out_dir))
    # Validate the directory and --resume before any task starts; an annotations-only
    # run also checks the run identity here (a rendered one in its first task, which
    # knows the scene's skeletons).
    if annotations_only:
        generate(out, count=count, seed=seed, config=config, shard=shard, resume=resume,
                 limit=0)
    else:
        layout.precheck_dir(Path(out), resume)
    todo = layout.pending(Path(out), count, shard)
    started = False
    if not ray.is_initialized():
        if address in (None, "local"):
            ray.init(num_cpus=num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1",
                     log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        size = chunk_size or max(1, -(-len(todo) // (4 * cpus)))
        task = ray.remote(run_task)
        pending = {task.remote(out, count, seed, config, c, blend, annotations_only): len(c)
                   for c in chunks(todo, size)}
        n_tasks = len(pending)
        bar = Progress(len(todo), progress_stream, label="dataset (ray)")
        written, pids = 0, set()
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    n = pending.pop(ref)
                    res = ray.get(ref)
                    written += res["written"]
                    pids.add(res["pid"])
                    bar.update(n)
        finally:
            bar.close()
    finally:
        if started:
            ray.shutdown()
    remaining = len(layout.pending(Path(out), count, shard))
    return {"written": written, "remaining": remaining, "tasks": n_tasks,
            "workers": sorted(pids)}
