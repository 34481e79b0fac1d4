"""Output layout, shards, the manifest and resume (all writes atomic).

A dataset directory::

    dataset.json                 seed, count, normalised config and its hash
    manifest.jsonl               one line per finished sample (any order)
    annotations/00000/000000042.json
    images/00000/000000042.png   (depth/…exr, masks/…png when asked for)

Samples are grouped 1,000 per sub-folder. A sample is *finished* when its manifest
line exists and its annotation file has the SHA-256 recorded there; its files are
written (each to a temporary name, then renamed) before the annotation, and the
annotation before the manifest line. ``--resume`` therefore redoes exactly the
samples without a valid line — whatever moment a run was killed at.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil

from ..errors import HandRigError
from ..jsonio import loads_json, write_atomic, write_json

log = logging.getLogger(__name__)

DATASET_FORMAT = "hand_rig.dataset"
MANIFEST = "manifest.jsonl"
INFO = "dataset.json"
PER_FOLDER = 1000
#: Extension of each pass's files and their folder.
PASS_FILES = {"image": ("images", ".png"), "depth": ("depth", ".exr"),
              "mask": ("masks", ".png")}
_SHARD_RE = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


def parse_shard(text):
    """Parse a shard spec ``I/N`` (0-based ``I``, ``0 <= I < N``).

    Parameters
    ----------
    text : str or None
        ``None`` means the whole run (``0/1``).

    Returns
    -------
    tuple of int
        ``(I, N)``.
    """
    if text is None:
        return 0, 1
    m = _SHARD_RE.match(str(text))
    if not m:
        raise HandRigError(f"expected I/N with integers, e.g. 3/10; got {text!r}",
                           where="--shard")
    i, n = int(m.group(1)), int(m.group(2))
    if n < 1 or i >= n:
        raise HandRigError(f"need N >= 1 and 0 <= I < N (I is 0-based); got {text!r}",
                           where="--shard")
    return i, n


def shard_indices(count, shard):
    """Sample indices of one shard: a contiguous block of ``range(count)``.

    Parameters
    ----------
    count : int
    shard : tuple of int
        ``(I, N)``.

    Returns
    -------
    range
    """
    i, n = shard
    return range(i * count // n, (i + 1) * count // n)


def sample_stem(index):
    """Relative path stem of a sample, e.g. ``00000/000000042``."""
    return f"{index // PER_FOLDER:05d}/{index:09d}"


def sample_files(index, passes):
    """Relative paths of a sample's files.

    Parameters
    ----------
    index : int
    passes : list of str
        Render passes (``image``, ``depth``, ``mask``); empty for annotations only.

    Returns
    -------
    dict
        ``"annotation"`` and each pass name -> relative path (POSIX string).
    """
    stem = sample_stem(index)
    out = {p: f"{PASS_FILES[p][0]}/{stem}{PASS_FILES[p][1]}" for p in passes}
    out["annotation"] = f"annotations/{stem}.json"
    return out


def write_file(path, data, durable=False):
    """Atomic write (temporary name in the same folder, then rename).

    :func:`hand_rig.core.jsonio.write_atomic` without ``fsync`` unless asked:
    a process killed at any moment leaves the old file or the new one either way, and
    after a power loss a file that did not reach the disk fails its SHA-256 check in
    the manifest, so the sample is redone on ``--resume``.

    Parameters
    ----------
    path : pathlib.Path
    data : bytes
    durable : bool
        ``fsync`` before the rename.
    """
    write_atomic(path, data, durable=durable)


def sha256_file(path):
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def precheck_dir(out_dir, resume, need_bytes=1_000_000, indices=None):
    """Checks that need no run identity: creatable, writable, not full, ``--resume``.

    Parameters
    ----------
    out_dir : pathlib.Path
    resume : bool
        Allow a directory that already has finished samples.
    need_bytes : int
        Free space the run needs at least; less is refused (directory "full").
    indices : iterable of int, optional
        The samples this process will do (its shard). Finished samples of *other*
        shards in a shared directory are no reason to refuse; without ``indices`` any
        finished sample is.

    Raises
    ------
    HandRigError
    """
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HandRigError(f"cannot create the output directory: {exc.strerror}",
                           where=str(out_dir)) from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise HandRigError("output directory is not writable", where=str(out_dir))
    free = shutil.disk_usage(out_dir).free
    if free < need_bytes:
        raise HandRigError(f"output directory is full: {free / 1e6:.1f} MB free, the run needs "
                           f"about {need_bytes / 1e6:.1f} MB", where=str(out_dir))
    if (out_dir / MANIFEST).exists() and not (out_dir / INFO).exists():
        raise HandRigError(f"{MANIFEST} without {INFO}: not a hand_rig dataset directory",
                           where=str(out_dir))
    if (out_dir / MANIFEST).exists() and (out_dir / MANIFEST).stat().st_size and not resume:
        mine = None if indices is None else set(indices)
        if mine is None or mine & set(read_manifest(out_dir, verify=False)):
            raise HandRigError("the directory already has finished samples of this shard; "
                               "pass --resume to continue this run, or use a new --out "
                               "directory", where=str(out_dir))


def prepare_dir(out_dir, info, resume, need_bytes, indices=None):
    """Create/check the output directory and its ``dataset.json`` before any sample.

    Parameters
    ----------
    out_dir : pathlib.Path
    info : dict
        The run's identity (seed, count, config, hash); stored in ``dataset.json``.
    resume : bool
        Allow a directory that already has finished samples of the same run.
    need_bytes : int
        Free space the run needs at least; less is refused (directory "full").
    indices : iterable of int, optional
        This process's samples (see :func:`precheck_dir`).

    Raises
    ------
    HandRigError
        Not writable, full, another run's directory, or finished samples without
        ``--resume``.
    """
    precheck_dir(out_dir, resume, need_bytes, indices)
    path = out_dir / INFO
    if path.exists():
        try:
            old = loads_json(path.read_text(encoding="utf-8"), where=str(path))
        except (OSError, UnicodeDecodeError):
            old = None
        for key in ("seed", "count", "config_hash"):
            if not isinstance(old, dict) or old.get(key) != info[key]:
                raise HandRigError(
                    f"the directory holds another run ({key} "
                    f"{None if not isinstance(old, dict) else old.get(key)!r}, this run "
                    f"{info[key]!r}); use a new --out directory", where=str(path))
    try:
        write_json(path, info)
    except OSError as exc:
        raise HandRigError(f"cannot write: {exc.strerror}", where=str(path)) from None


def pending(out_dir, count, shard):
    """Unfinished sample indices of a shard (from the manifest).

    Parameters
    ----------
    out_dir : pathlib.Path
    count : int
    shard : tuple of int

    Returns
    -------
    list of int
    """
    done = read_manifest(out_dir)
    return [i for i in shard_indices(count, shard) if i not in done]


def read_manifest(out_dir, verify=True):
    """Finished samples of a directory: index -> manifest entry.

    A truncated last line (a run killed while appending) is ignored, and so is an
    entry whose annotation file is missing or whose SHA-256 differs (``verify``).

    Parameters
    ----------
    out_dir : pathlib.Path
    verify : bool
        Check each annotation's hash.

    Returns
    -------
    dict of int to dict
    """
    path = out_dir / MANIFEST
    done = {}
    if not path.exists():
        return done
    with open(path, encoding="utf-8", errors="replace") as fh:
        for n, line in enumerate(fh, 1):
            if not line.endswith("\n"):
                log.info("%s: ignoring the truncated line %d", path, n)
                break
            try:
                entry = json.loads(line)
                index = int(entry["index"])
                ann = out_dir / entry["files"]["annotation"]
            except (ValueError, KeyError, TypeError):
                log.warning("%s: ignoring malformed line %d", path, n)
                continue
            if verify and (not ann.is_file() or sha256_file(ann) != entry.get("sha256")):
                log.info("%s: sample %d is not finished (annotation missing or changed)",
                         path, index)
                continue
            done[index] = entry
    return done


class Manifest:
    """Appends one line per finished sample to ``manifest.jsonl``.

    Each line is written with a single ``write`` on an ``O_APPEND`` descriptor, so
    concurrent shards writing the same manifest on a local file system never
    interleave within a line (``durable=True`` also syncs each line). A truncated
    final line left by a killed run is terminated first so the next line starts clean.

    Parameters
    ----------
    out_dir : pathlib.Path
    """

    def __init__(self, out_dir, durable=False):
        self.durable = durable
        self.path = out_dir / MANIFEST
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        size = os.fstat(self._fd).st_size
        if size:
            with open(self.path, "rb") as fh:
                fh.seek(size - 1)
                if fh.read(1) != b"\n":
                    os.write(self._fd, b"\n")

    def add(self, index, files, sha256):
        """Record a finished sample.

        Parameters
        ----------
        index : int
        files : dict
            Relative file paths (from :func:`sample_files`).
        sha256 : str
            Hash of the annotation file.
        """
        line = json.dumps({"index": index, "files": files, "sha256": sha256},
                          sort_keys=True, separators=(",", ":")) + "\n"
        os.write(self._fd, line.encode("utf-8"))
        if self.durable:
            os.fsync(self._fd)

    def close(self):
        """Close the descriptor."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def remove_stale_temps(out_dir, indices):
    """Delete temporary files (``.NAME.*.tmp…``) a killed run left for ``indices``.

    Only the given samples' temporaries are touched, so shards sharing the directory
    never delete each other's files in flight.

    Parameters
    ----------
    out_dir : pathlib.Path
    indices : iterable of int
        Samples this process is about to (re)do.

    Returns
    -------
    int
        How many were removed.
    """
    wanted = set(indices)
    n = 0
    for sub in ("annotations",) + tuple(f for f, _ in PASS_FILES.values()):
        base = out_dir / sub
        if not base.is_dir():
            continue
        for p in base.rglob(".*.tmp*"):
            try:
                index = int(p.name[1:].split(".", 1)[0])
            except ValueError:
                continue
            if index in wanted:
                try:
                    p.unlink()
                    n += 1
                except OSError:
                    pass
    return n
