"""Captured motion as joint angles (paper §3.4): CSV files, markers, unit checks.

A :class:`Capture` is a sequence of frames of the 25 joint DOFs (degrees, SPEC §1
order), NaN where a DOF was not captured. It comes from

* a CSV of joint angles (:func:`read_angles_csv`): one column per DOF name, plus
  optional ``frame``, ``time`` and ``cycle`` columns;
* a CSV of marker positions (:func:`read_markers_csv`): columns ``<point>.x``,
  ``<point>.y`` and (3-D) ``<point>.z`` for the joint centres of SPEC §4
  (``POINT_NAMES``); the angles are measured from the line segments between the
  markers (:func:`angles_from_markers`, :func:`flexion_from_markers_2d`);
* a BVH file or a Blender action (Blender layer: ``hand_rig.blender.bvh_capture``
  and ``hand_rig.blender.fit_ops``), both turned into joint positions and measured
  like markers.

Units are checked: a file whose angles all lie within +-pi while the hand moves is
refused as "radians by mistake" unless the caller says the unit is radians.
"""

from __future__ import annotations

import csv
import io
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import HandRigError
from .fk import euler_xyz_matrix
from .jsonio import read_text
from .skeleton import DOF_AXIS, DOF_LINK, DOF_NAMES, LINKS, POINT_NAMES, Skeleton

log = logging.getLogger(__name__)

_N = len(DOF_NAMES)
_DOF_INDEX = {n: i for i, n in enumerate(DOF_NAMES)}
_POINT_INDEX = {n: i for i, n in enumerate(POINT_NAMES)}
#: Columns of a capture CSV that are not DOFs.
META_COLUMNS = ("frame", "time", "cycle")
#: Refuse capture files larger than this (bytes).
MAX_CSV_BYTES = 256 * 1024 * 1024
#: Below this largest |angle| (degrees) a moving hand is taken to be in radians.
RADIANS_MAX_ABS = math.pi + 0.05
#: ... provided some DOF moves by at least this much (in the file's unit).
RADIANS_MIN_RANGE = 0.3
#: Joint centres rigid on the carpus (heads of the metacarpals, tails of the rigid ones):
#: the markers that give the pose of the palm.
CARPUS_POINTS = ("wrist", "thumb.tm", "index.cmc", "middle.cmc", "ring.hm", "little.hm",
                 "index.mcp", "middle.mcp")


@dataclass
class Capture:
    """One captured motion: joint angles per frame.

    Attributes
    ----------
    name : str
        Where it came from (file name), used in messages and reports.
    angles_deg : numpy.ndarray
        Shape ``(N, 25)``, degrees, SPEC DOF order; NaN where not captured.
    frame : numpy.ndarray
        Shape ``(N,)``, frame numbers (``0..N-1`` if the file had none).
    cycle : numpy.ndarray
        Shape ``(N,)`` int, flex/extension cycle of each frame (0 if unknown); used
        to cross-validate by cycle.
    time : numpy.ndarray or None
        Shape ``(N,)`` seconds, if the file had a ``time`` column.
    warnings : list of str
        Problems found while reading (dropped rows, ...).
    """

    name: str
    angles_deg: np.ndarray
    frame: np.ndarray = None
    cycle: np.ndarray = None
    time: np.ndarray = None
    warnings: list = field(default_factory=list)

    def __post_init__(self):
        a = np.asarray(self.angles_deg, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != _N:
            raise HandRigError(f"expected angles of shape (N, {_N}); got {a.shape}",
                               where=self.name)
        if np.isinf(a).any():
            r, k = map(int, np.argwhere(np.isinf(a))[0])
            raise HandRigError(f"angle is infinite in row {r}", where=f"{self.name}: "
                               f"{DOF_NAMES[k]}")
        self.angles_deg = a
        n = a.shape[0]
        self.frame = np.arange(n) if self.frame is None else np.asarray(self.frame)
        self.cycle = (np.zeros(n, dtype=np.int64) if self.cycle is None
                      else np.asarray(self.cycle, dtype=np.int64))
        if self.frame.shape != (n,) or self.cycle.shape != (n,):
            raise HandRigError("frame/cycle columns must have one value per row",
                               where=self.name)

    @property
    def n_frames(self):
        """Number of frames."""
        return self.angles_deg.shape[0]

    @property
    def present(self):
        """Shape ``(25,)`` bool: DOFs captured in at least one frame."""
        return ~np.all(np.isnan(self.angles_deg), axis=0)

    def subset(self, rows):
        """A capture of some rows only.

        Parameters
        ----------
        rows : array_like
            Boolean mask or indices.

        Returns
        -------
        Capture
        """
        t = None if self.time is None else self.time[rows]
        return Capture(self.name, self.angles_deg[rows], self.frame[rows], self.cycle[rows], t,
                       list(self.warnings))

    def to_csv_text(self):
        """The capture as CSV text (``frame``, ``cycle``, captured DOFs; degrees).

        Returns
        -------
        str
        """
        cols = [k for k in range(_N) if self.present[k]]
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["frame", "cycle"] + [DOF_NAMES[k] for k in cols])
        for i in range(self.n_frames):
            w.writerow([int(self.frame[i]), int(self.cycle[i])] +
                       ["" if math.isnan(v) else f"{v:.3f}" for v in self.angles_deg[i, cols]])
        return buf.getvalue()


def pool(captures):
    """Stack several captures into one array.

    Parameters
    ----------
    captures : sequence of Capture
        The captures.

    Returns
    -------
    numpy.ndarray
        Shape ``(sum N, 25)`` degrees.
    """
    if not captures:
        raise HandRigError("no capture given")
    return np.concatenate([c.angles_deg for c in captures], axis=0)


# -- unit checks --------------------------------------------------------------------
def check_units(angles, where, unit="deg"):
    """Return angles in degrees; refuse radians given as degrees.

    Parameters
    ----------
    angles : numpy.ndarray
        Shape ``(N, K)`` in the file's unit, NaN allowed.
    where : str
        File name for messages.
    unit : {"deg", "rad", "auto"}
        The file's unit: ``"deg"`` refuses data that look like radians, ``"rad"``
        converts, ``"auto"`` converts with a warning.

    Returns
    -------
    angles_deg : numpy.ndarray
    converted : bool
        True if the data were converted from radians.
    """
    if unit not in ("deg", "rad", "auto"):
        raise HandRigError(f"unit must be 'deg', 'rad' or 'auto'; got {unit!r}", where="unit")
    if unit == "rad":
        return np.rad2deg(angles), True
    finite = angles[np.isfinite(angles)]
    if finite.size == 0:
        return angles, False
    biggest = float(np.max(np.abs(finite)))
    cols = np.isfinite(angles).any(axis=0)
    ranges = np.nanmax(angles[:, cols], axis=0) - np.nanmin(angles[:, cols], axis=0)
    moving = float(ranges.max())
    if biggest <= RADIANS_MAX_ABS and moving >= RADIANS_MIN_RANGE:
        msg = (f"angles look like radians (largest |angle| {biggest:.3g} while joints move "
               f"by up to {moving:.3g}); hand_rig captures are in degrees")
        if unit == "auto":
            log.warning("%s: %s; converting to degrees", where, msg)
            return np.rad2deg(angles), True
        raise HandRigError(msg + ": convert the file or pass --unit rad", where=where)
    return angles, False


# -- CSV ------------------------------------------------------------------------------
def _read_table(path):
    """Header and rows of a CSV file (``#`` comment lines skipped)."""
    path = Path(path)
    text = read_text(path, MAX_CSV_BYTES, encoding="utf-8-sig")
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise HandRigError("file has no header row", where=str(path))
    reader = csv.reader([ln for _, ln in lines])
    rows = list(reader)
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise HandRigError(f"column {dup!r} appears twice", where=f"{path}: header")
    body = []
    for (lineno, _), row in zip(lines[1:], rows[1:]):
        if len(row) != len(header):
            raise HandRigError(f"expected {len(header)} values; got {len(row)}",
                               where=f"{path}:{lineno}")
        body.append((lineno, row))
    if not body:
        raise HandRigError("file has a header but no data rows", where=str(path))
    return header, body


def _parse_cell(text, where):
    text = text.strip()
    if text == "" or text.lower() in ("nan", "na"):
        return math.nan
    try:
        v = float(text)
    except ValueError:
        raise HandRigError(f"expected a number; got {text!r}", where=where) from None
    if math.isinf(v):
        raise HandRigError(f"expected a finite number; got {text!r}", where=where)
    return v


def _numeric(header, body, path):
    data = np.empty((len(body), len(header)))
    for r, (lineno, row) in enumerate(body):
        for c, cell in enumerate(row):
            data[r, c] = _parse_cell(cell, f"{path}:{lineno}: {header[c]}")
    return data


def _meta(header, data, path):
    out = {}
    for name in META_COLUMNS:
        if name in header:
            col = data[:, header.index(name)]
            if np.isnan(col).any():
                r = int(np.flatnonzero(np.isnan(col))[0])
                raise HandRigError(f"missing value in row {r + 1}", where=f"{path}: {name}")
            out[name] = col
    cycle = out.get("cycle")
    if cycle is not None and np.any(cycle != np.round(cycle)):
        raise HandRigError("cycle numbers must be integers", where=f"{path}: cycle")
    return out


def _drop_empty_rows(angles, meta, name):
    empty = np.all(np.isnan(angles), axis=1)
    warnings = []
    if empty.any():
        warnings.append(f"{name}: {int(empty.sum())} row(s) without any angle dropped")
        log.warning(warnings[-1])
        angles = angles[~empty]
        meta = {k: v[~empty] for k, v in meta.items()}
    if angles.shape[0] == 0:
        raise HandRigError("no row holds an angle", where=name)
    return angles, meta, warnings


def read_angles_csv(path, unit="deg"):
    """Read a CSV of joint angles (SPEC §3).

    Parameters
    ----------
    path : str or os.PathLike
        The file: a header with DOF names (any subset of the 25, any order) and
        optionally ``frame``, ``time`` and ``cycle``; one row per frame; empty cells
        or ``nan`` for angles not captured; ``#`` lines are comments.
    unit : {"deg", "rad", "auto"}
        Unit of the angle columns (see :func:`check_units`).

    Returns
    -------
    Capture

    Raises
    ------
    HandRigError
        Unknown column, non-numeric cell, ragged row, radians given as degrees.
    """
    header, body = _read_table(path)
    unknown = [h for h in header if h not in _DOF_INDEX and h not in META_COLUMNS]
    if unknown:
        hint = (" (this looks like a marker CSV: use the markers input)"
                if unknown[0].endswith((".x", ".y", ".z")) else "")
        raise HandRigError(f"unknown column {unknown[0]!r}: expected DOF names such as "
                           f"'index.mcp.flex' or {', '.join(META_COLUMNS)}{hint}",
                           where=f"{path}: header")
    dof_cols = [h for h in header if h in _DOF_INDEX]
    if not dof_cols:
        raise HandRigError("no DOF column (e.g. 'index.mcp.flex')", where=f"{path}: header")
    data = _numeric(header, body, path)
    meta = _meta(header, data, path)
    angles = np.full((len(body), _N), np.nan)
    for h in dof_cols:
        angles[:, _DOF_INDEX[h]] = data[:, header.index(h)]
    angles, meta, warnings = _drop_empty_rows(angles, meta, str(path))
    angles, converted = check_units(angles, str(path), unit)
    if converted and unit == "auto":
        warnings.append(f"{path}: angles converted from radians")
    frame = meta.get("frame")
    return Capture(str(path), angles, None if frame is None else frame.astype(np.int64),
                   meta.get("cycle"), meta.get("time"), warnings)


# -- markers --------------------------------------------------------------------------
def read_markers_csv(path, skeleton=None, side="R"):
    """Read a CSV of marker positions and measure the joint angles.

    Parameters
    ----------
    path : str or os.PathLike
        Header with ``<point>.x``, ``<point>.y`` and optionally ``<point>.z`` per
        joint centre (``POINT_NAMES``, e.g. ``index.pip.x``), plus optional
        ``frame``, ``time``, ``cycle``. Any length unit (angles are scale free).
        With ``.z`` columns the markers are 3-D (:func:`angles_from_markers`: all
        25 DOFs); without, they are image points of a side view
        (:func:`flexion_from_markers_2d`: flexion of MCP, PIP, DIP and thumb joints).
    skeleton : Skeleton, optional
        Rest geometry the 3-D angles are measured against; default
        ``Skeleton.default(side)``.
    side : {"R", "L"}
        Hand side (used when ``skeleton`` is not given).

    Returns
    -------
    Capture
    """
    header, body = _read_table(path)
    dims = {}
    for h in header:
        if h in META_COLUMNS:
            continue
        point, dot, axis = h.rpartition(".")
        if not dot or axis not in ("x", "y", "z") or point not in _POINT_INDEX:
            raise HandRigError(f"unknown column {h!r}: expected '<joint centre>.x|y|z' with "
                               f"a joint centre such as 'index.pip' or {', '.join(META_COLUMNS)}",
                               where=f"{path}: header")
        dims.setdefault(point, set()).add(axis)
    if not dims:
        raise HandRigError("no marker column (e.g. 'index.pip.x')", where=f"{path}: header")
    has_z = {p for p, a in dims.items() if "z" in a}
    if has_z and len(has_z) != len(dims):
        p = next(p for p in dims if p not in has_z)
        raise HandRigError("some markers have a .z column and some do not", where=f"{path}: {p}")
    for p, a in dims.items():
        need = {"x", "y", "z"} if has_z else {"x", "y"}
        if a != need:
            raise HandRigError(f"missing column {p}.{sorted(need - a)[0]}",
                               where=f"{path}: header")
    dim = 3 if has_z else 2
    data = _numeric(header, body, path)
    meta = _meta(header, data, path)
    pts = np.full((len(body), len(POINT_NAMES), dim), np.nan)
    for p in dims:
        for a, axis in enumerate("xyz"[:dim]):
            pts[:, _POINT_INDEX[p], a] = data[:, header.index(f"{p}.{axis}")]
    if dim == 3:
        skel = skeleton or Skeleton.default(side)
        angles = angles_from_markers(pts, skel, where=str(path))
    else:
        angles = flexion_from_markers_2d(pts, where=str(path))
    angles, meta, warnings = _drop_empty_rows(angles, meta, str(path))
    frame = meta.get("frame")
    return Capture(str(path), angles, None if frame is None else frame.astype(np.int64),
                   meta.get("cycle"), meta.get("time"), warnings)


def _similarity(src, dst, weight):
    """Batched weighted similarity transform (Umeyama) taking ``src`` onto ``dst``.

    ``src`` (P, 3) rest points; ``dst`` (N, P, 3); ``weight`` (N, P) 0/1.
    Returns rotation (N, 3, 3), scale (N,), translation (N, 3).
    """
    wsum = weight.sum(axis=1)
    w = weight / np.maximum(wsum, 1e-12)[:, None]
    mu_s = np.einsum("np,pk->nk", w, src)
    mu_d = np.einsum("np,npk->nk", w, dst)
    s0 = src[None, :, :] - mu_s[:, None, :]
    d0 = dst - mu_d[:, None, :]
    cov = np.einsum("np,npi,npj->nij", w, d0, s0)
    u, sv, vt = np.linalg.svd(cov)
    det = np.sign(np.linalg.det(u @ vt))
    fix = np.ones((len(det), 3))
    fix[:, 2] = det
    rot = (u * fix[:, None, :]) @ vt
    var_s = np.einsum("np,npk,npk->n", w, s0, s0)
    scale = np.sum(sv * fix, axis=1) / np.maximum(var_s, 1e-30)
    trans = mu_d - scale[:, None] * np.einsum("nij,nj->ni", rot, mu_s)
    return rot, scale, trans


def angles_from_markers(points, skeleton, where="markers"):
    """Joint angles from 3-D joint-centre markers, measured along the chain.

    The pose of the palm comes from the markers rigid on the carpus
    (``CARPUS_POINTS``, a least-squares similarity fit, so any length unit works).
    Then, proximal to distal, each moving link's segment (marker at its head to
    marker at its tail) is expressed in the frame its parent carries it in, and
    its flexion (towards the palm) and abduction are read off that direction: the
    paper's angle between consecutive line segments, resolved into the two axes of
    the joint. A joint with only flexion (PIP, DIP, thumb IP) uses the segment's
    projection on its flexion plane.

    Parameters
    ----------
    points : array_like
        Shape ``(N, 25, 3)``, ``POINT_NAMES`` order; NaN for a missing marker.
    skeleton : Skeleton
        Rest geometry (which direction each link points at zero angles).
    where : str
        Name for messages.

    Returns
    -------
    numpy.ndarray
        Shape ``(N, 25)`` degrees; NaN where the markers needed are missing.

    Raises
    ------
    HandRigError
        Fewer than three carpus markers in every frame.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (len(POINT_NAMES), 3):
        raise HandRigError(f"expected markers of shape (N, {len(POINT_NAMES)}, 3); "
                           f"got {pts.shape}", where=where)
    n = pts.shape[0]
    carpus = [_POINT_INDEX[p] for p in CARPUS_POINTS]
    src = skeleton.points[carpus]
    dst = pts[:, carpus]
    ok = np.isfinite(dst).all(axis=2)
    weight = ok.astype(np.float64)
    dst = np.where(ok[..., None], dst, 0.0)
    enough = ok.sum(axis=1) >= 3
    if not enough.any():
        raise HandRigError(f"need at least 3 of the carpus markers {', '.join(CARPUS_POINTS)} "
                           f"in a frame to place the palm; no frame has them", where=where)
    weight[~enough] = 1.0  # placeholder rows, blanked below
    rot, scale, trans = _similarity(src, dst, weight)
    # Points in the rest (model) frame and unit: undo the palm's similarity transform.
    local = np.einsum("nji,npj->npi", rot, pts - trans[:, None, :]) / scale[:, None, None]
    local[~enough] = np.nan
    # A missing carpus marker is rigid on the palm: take it from the rest geometry.
    for j in carpus:
        gone = ~np.isfinite(local[:, j]).all(axis=1) & enough
        local[gone, j] = skeleton.points[j]
    out = np.full((n, _N), np.nan)
    rest = skeleton.rest
    frames = np.empty((n, len(LINKS), 3, 3))
    frames[:, 0] = rest[0, :3, :3]
    dof_of = {}
    for k in range(_N):
        dof_of.setdefault(int(DOF_LINK[k]), {})[int(DOF_AXIS[k])] = k
    signs = skeleton.abd_signs
    for i, link in enumerate(LINKS):
        if i == 0:
            continue
        p = link.parent
        offset = rest[p, :3, :3].T @ rest[i, :3, :3]
        g = frames[:, p] @ offset
        axes = dof_of.get(i)
        if not axes:
            frames[:, i] = g
            continue
        seg = local[:, _POINT_INDEX[link.tail]] - local[:, _POINT_INDEX[link.head]]
        v = np.einsum("nji,nj->ni", g, seg)
        flex = np.arctan2(v[:, 2], v[:, 1]) if 2 not in axes else \
            np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1]))
        euler = np.zeros((n, 3))
        euler[:, 0] = flex
        if 2 in axes:
            euler[:, 2] = np.arctan2(-v[:, 0], v[:, 1])
        frames[:, i] = g @ euler_xyz_matrix(euler)
        out[:, axes[0]] = np.rad2deg(flex)
        if 2 in axes:
            k = axes[2]
            out[:, k] = np.rad2deg(euler[:, 2]) * signs[k]
    return out


#: Hinge chains measured from 2-D image markers: (DOF, previous point, joint, next point).
_HINGES_2D = tuple(
    [("thumb.mcp.flex", "thumb.tm", "thumb.mcp", "thumb.ip"),
     ("thumb.ip.flex", "thumb.mcp", "thumb.ip", "thumb.tip")]
    + [(f"{f}.{j}.flex", f"{f}.{a}", f"{f}.{j}", f"{f}.{b}")
       for f in ("index", "middle", "ring", "little")
       for a, j, b in ((("cmc" if f in ("index", "middle") else "hm"), "mcp", "pip"),
                       ("mcp", "pip", "dip"), ("pip", "dip", "tip"))])


def flexion_from_markers_2d(points, where="markers"):
    """Flexion angles from 2-D image markers, as the paper measures them (§3.4).

    At each hinge the angle between the two line segments that meet there (marker
    before to joint, joint to marker after) is the joint's flexion. The sense is
    the same for every joint of a side view; it is chosen so that the angles are
    mostly positive (a hand flexes much further than it hyperextends). Only
    flexion is measured (a side view does not see abduction).

    Parameters
    ----------
    points : array_like
        Shape ``(N, 25, 2)`` image coordinates, ``POINT_NAMES`` order; NaN for a
        missing marker.
    where : str
        Name for messages.

    Returns
    -------
    numpy.ndarray
        Shape ``(N, 25)`` degrees; NaN for DOFs not measured.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (len(POINT_NAMES), 2):
        raise HandRigError(f"expected image markers of shape (N, {len(POINT_NAMES)}, 2); "
                           f"got {pts.shape}", where=where)
    out = np.full((pts.shape[0], _N), np.nan)
    for dof, a, j, b in _HINGES_2D:
        u = pts[:, _POINT_INDEX[j]] - pts[:, _POINT_INDEX[a]]
        v = pts[:, _POINT_INDEX[b]] - pts[:, _POINT_INDEX[j]]
        cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
        dot = np.einsum("ni,ni->n", u, v)
        out[:, _DOF_INDEX[dof]] = np.rad2deg(np.arctan2(cross, dot))
    if np.isfinite(out).any() and np.nansum(out) < 0:
        out = -out
    if not np.isfinite(out).any():
        raise HandRigError("no joint has its three markers (e.g. index.mcp, index.pip, "
                           "index.dip)", where=where)
    return out


def read_capture(path, unit="deg", skeleton=None, side="R"):
    """Read a capture file of any supported kind, chosen by its content.

    Parameters
    ----------
    path : str or os.PathLike
        A joint-angle CSV or a marker CSV (``.bvh`` files need Blender: see
        ``hand_rig.blender.bvh_capture``).
    unit : {"deg", "rad", "auto"}
        Unit of a joint-angle CSV.
    skeleton : Skeleton, optional
        Rest geometry for 3-D markers.
    side : {"R", "L"}
        Hand side for markers.

    Returns
    -------
    Capture
    """
    path = Path(path)
    if path.suffix.lower() == ".bvh":
        raise HandRigError("BVH files are read with Blender's BVH importer: run the command "
                           "with Blender's Python (bpy), e.g. .venv/blender-5.3/bin/python",
                           where=str(path))
    header, _ = _read_table(path)
    if any(h.endswith((".x", ".y", ".z")) for h in header):
        return read_markers_csv(path, skeleton=skeleton, side=side)
    return read_angles_csv(path, unit=unit)
