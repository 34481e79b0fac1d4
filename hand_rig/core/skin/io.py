"""Reading and writing range scans: NPZ range images, PLY point clouds, markers JSON.

Scan file (SPEC §4): NPZ with ``points`` (H, W, 3) float32 (NaN = no return) and
``markers`` (M, 3); optionally ``view`` ("palmar"/"dorsal"). PLY point clouds (ASCII
or binary, vertex ``x, y, z``) carry their markers in a JSON file beside them
(``{"markers": [[x, y, z], ...]}``). Units are explicit: ``"m"`` or ``"mm"``; nothing
is rescaled silently, and an implausible hand size is an error. NPZ files are always
read with ``allow_pickle=False``.
"""

from __future__ import annotations

import io as _io
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import HandRigError
from ..jsonio import read_json, write_atomic

#: Unit name -> factor to metres.
UNITS = {"m": 1.0, "mm": 1e-3}
#: Refuse scan files larger than this (bytes).
MAX_SCAN_BYTES = 512 * 1024 * 1024
#: Plausible extent (metres) of the object above the platform: a hand, with margin.
PLAUSIBLE_EXTENT_M = (0.04, 0.6)


@dataclass
class Scan:
    """One range scan, in metres.

    Attributes
    ----------
    points : numpy.ndarray
        ``(H, W, 3)`` range image or ``(N, 3)`` cloud, float64, NaN = no return.
    markers : numpy.ndarray
        ``(M, 3)``; NaN rows are markers not seen in this scan.
    view : str or None
        ``"palmar"``, ``"dorsal"`` or ``None`` when the file does not say.
    path : str
        Where it was read from (for messages).
    """

    points: np.ndarray
    markers: np.ndarray
    view: str | None
    path: str

    @property
    def cloud(self):
        """All finite points, shape ``(N, 3)``."""
        p = self.points.reshape(-1, 3)
        return p[np.isfinite(p).all(axis=1)]


def unit_factor(units):
    """Factor from ``units`` to metres.

    Parameters
    ----------
    units : {"m", "mm"}

    Returns
    -------
    float
    """
    if units not in UNITS:
        raise HandRigError(f"must be 'm' or 'mm'; got {units!r}", where="units")
    return UNITS[units]


def _check_size(path):
    try:
        size = os.stat(path).st_size
    except OSError as exc:
        raise HandRigError(f"cannot read file: {exc.strerror}", where=str(path)) from None
    if size == 0:
        raise HandRigError("file is empty", where=str(path))
    if size > MAX_SCAN_BYTES:
        raise HandRigError(f"file is {size} bytes; refusing files over {MAX_SCAN_BYTES} bytes",
                           where=str(path))


def _check_points(points, where):
    p = np.asarray(points)
    if p.dtype.kind not in "fiu":
        raise HandRigError(f"points must be numbers; got dtype {p.dtype}", where=where)
    if p.ndim not in (2, 3) or p.shape[-1] != 3:
        raise HandRigError(f"points must have shape (H, W, 3) or (N, 3); got {p.shape}",
                           where=where)
    p = p.astype(np.float64)
    inf = np.isinf(p).any(axis=-1)
    if inf.any():
        raise HandRigError(f"{int(inf.sum())} points are infinite (use NaN for no return)",
                           where=where)
    partial = np.isnan(p).any(axis=-1) & ~np.isnan(p).all(axis=-1)
    if partial.any():
        raise HandRigError(f"{int(partial.sum())} points have NaN in some coordinates only",
                           where=where)
    return p


def _check_markers(markers, where):
    m = np.asarray(markers)
    if m.dtype.kind not in "fiu" or m.ndim != 2 or m.shape[1] != 3:
        raise HandRigError(f"markers must be numbers of shape (M, 3); got {m.dtype} {m.shape}",
                           where=where)
    m = m.astype(np.float64)
    if np.isinf(m).any():
        raise HandRigError("markers contain infinite values", where=where)
    return m


def check_plausible(points_m, where, units):
    """Refuse a cloud whose extent is not that of a hand on a platform.

    Parameters
    ----------
    points_m : numpy.ndarray
        ``(N, 3)`` finite points, metres.
    where : str
        File name for the message.
    units : str
        The unit the file was read in (named in the message).
    """
    if len(points_m) == 0:
        raise HandRigError("scan has no valid points", where=where)
    ext = float(np.max(np.ptp(points_m, axis=0)))
    lo, hi = PLAUSIBLE_EXTENT_M
    if not lo <= ext <= hi:
        raise HandRigError(
            f"scan extent is {ext:.4g} m with units={units!r}; a scanned hand spans "
            f"{lo}-{hi} m (wrong units?)", where=where)


def load_scan(path, units="m", markers_path=None):
    """Read one scan (NPZ range image or PLY cloud).

    Parameters
    ----------
    path : str or os.PathLike
        ``.npz`` or ``.ply`` file.
    units : {"m", "mm"}
        Unit of the file's coordinates.
    markers_path : str or os.PathLike, optional
        Markers JSON for a PLY file; default: ``<path without .ply>.markers.json``.

    Returns
    -------
    Scan
        In metres.
    """
    factor = unit_factor(units)
    path = Path(path)
    _check_size(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        points, markers, view = _read_npz(path)
    elif suffix == ".ply":
        points = _read_ply(path)
        mpath = Path(markers_path) if markers_path else path.with_suffix(".markers.json")
        markers, view = read_markers(mpath)
    else:
        raise HandRigError(f"unknown scan format {suffix!r}; expected .npz or .ply",
                           where=str(path))
    points = points * factor
    markers = markers * factor
    flat = points.reshape(-1, 3)
    check_plausible(flat[np.isfinite(flat).all(axis=1)], str(path), units)
    return Scan(points, markers, view, str(path))


def _read_npz(path):
    where = str(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = set(data.files)
            if "points" not in keys or "markers" not in keys:
                raise HandRigError(f"expected arrays 'points' and 'markers'; found "
                                   f"{sorted(keys)}", where=where)
            points = _check_points(data["points"], f"{where}: points")
            markers = _check_markers(data["markers"], f"{where}: markers")
            view = None
            if "view" in keys:
                v = data["view"]
                if v.dtype.kind != "U" or v.ndim != 0:
                    raise HandRigError("view must be a string", where=f"{where}: view")
                view = str(v)
    except HandRigError:
        raise
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise HandRigError("contains pickled (object) arrays; refusing to unpickle",
                               where=where) from None
        raise HandRigError(f"not a readable NPZ file: {exc}", where=where) from None
    except (zipfile.BadZipFile, OSError, EOFError, KeyError) as exc:
        raise HandRigError(f"corrupt or truncated NPZ file: {exc}", where=where) from None
    if view not in (None, "palmar", "dorsal"):
        raise HandRigError(f"view must be 'palmar' or 'dorsal'; got {view!r}",
                           where=f"{where}: view")
    return points, markers, view


def read_markers(path):
    """Read a markers JSON file: ``{"markers": [[x, y, z] or null, ...], "view": ...}``.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    markers : numpy.ndarray
        ``(M, 3)``, NaN rows for ``null`` (not seen).
    view : str or None
    """
    data = read_json(path)
    where = str(path)
    if not isinstance(data, dict) or not isinstance(data.get("markers"), list):
        raise HandRigError("expected an object with a 'markers' list", where=where)
    rows = []
    for i, m in enumerate(data["markers"]):
        if m is None:
            rows.append([np.nan] * 3)
            continue
        if (not isinstance(m, list) or len(m) != 3
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in m)):
            raise HandRigError(f"expected [x, y, z] numbers or null; got {m!r}",
                               where=f"{where}: markers[{i}]")
        rows.append([float(c) for c in m])
    view = data.get("view")
    if view not in (None, "palmar", "dorsal"):
        raise HandRigError(f"must be 'palmar' or 'dorsal'; got {view!r}", where=f"{where}: view")
    return np.array(rows, dtype=np.float64).reshape(-1, 3), view


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}


def _read_ply(path):
    where = str(path)
    raw = Path(path).read_bytes()
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise HandRigError("not a PLY file (missing 'ply' magic or 'end_header')", where=where)
    nl = raw.find(b"\n", end)
    body = raw[nl + 1:] if nl >= 0 else b""
    try:
        header = raw[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise HandRigError("PLY header is not ASCII", where=where) from None
    fmt, elements = None, []
    for line in header[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format" and len(tok) >= 2:
            fmt = tok[1]
        elif tok[0] == "element" and len(tok) == 3:
            try:
                elements.append([tok[1], int(tok[2]), []])
            except ValueError:
                raise HandRigError(f"bad element line {line!r}", where=where) from None
        elif tok[0] == "property" and elements:
            if tok[1] == "list":
                elements[-1][2].append((tok[-1], None))
            elif tok[1] in _PLY_TYPES and len(tok) == 3:
                elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
            else:
                raise HandRigError(f"unknown property type in {line!r}", where=where)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise HandRigError(f"unknown PLY format {fmt!r}", where=where)
    if not elements or elements[0][0] != "vertex":
        raise HandRigError("PLY has no leading 'vertex' element", where=where)
    name, count, props = elements[0]
    names = [p[0] for p in props]
    if not {"x", "y", "z"} <= set(names):
        raise HandRigError(f"vertex needs x, y, z properties; got {names}", where=where)
    if any(t is None for _, t in props):
        raise HandRigError("list properties on vertices are not supported", where=where)
    if fmt == "ascii":
        text = body.decode("ascii", errors="replace").split("\n")
        rows = [ln for ln in text[:count] if ln.strip()]
        if len(rows) < count:
            raise HandRigError(f"truncated: header says {count} vertices, found {len(rows)}",
                               where=where)
        try:
            arr = np.loadtxt(_io.StringIO("\n".join(rows)), dtype=np.float64, ndmin=2)
        except ValueError as exc:
            raise HandRigError(f"bad vertex data: {exc}", where=where) from None
        if arr.shape[1] < len(names):
            raise HandRigError(f"vertex rows have {arr.shape[1]} values; expected "
                               f"{len(names)}", where=where)
        cols = {n: arr[:, i] for i, n in enumerate(names)}
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        dt = np.dtype([(n, order + t) for n, t in props])
        need = dt.itemsize * count
        if len(body) < need:
            raise HandRigError(f"truncated: {count} vertices need {need} bytes, file has "
                               f"{len(body)}", where=where)
        arr = np.frombuffer(body[:need], dtype=dt, count=count)
        cols = {n: arr[n].astype(np.float64) for n in names}
    pts = np.column_stack([cols["x"], cols["y"], cols["z"]])
    return _check_points(pts, where)


def save_scan_npz(path, points, markers, view=None):
    """Write a scan NPZ (compressed, float32) atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination ``.npz``.
    points : numpy.ndarray
        ``(H, W, 3)`` or ``(N, 3)`` metres.
    markers : numpy.ndarray
        ``(M, 3)`` metres.
    view : str, optional
        ``"palmar"`` or ``"dorsal"``.
    """
    arrays = {"points": np.asarray(points, np.float32), "markers": np.asarray(markers,
                                                                              np.float32)}
    if view is not None:
        arrays["view"] = np.array(str(view))
    save_npz(path, arrays)


def save_npz(path, arrays):
    """Write a dict of arrays as a compressed NPZ, atomically (temp file + rename).

    Parameters
    ----------
    path : str or os.PathLike
        Destination.
    arrays : dict
        Name -> array (no object arrays).
    """
    buf = _io.BytesIO()
    for k, v in arrays.items():
        if np.asarray(v).dtype.kind == "O":
            raise HandRigError("object arrays cannot be written", where=k)
    np.savez_compressed(buf, **arrays)
    write_atomic(path, buf.getvalue())


def write_ply(path, points, labels=None, faces=None, binary=True):
    """Write points (and optional faces, per-vertex ``label``) as PLY, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination.
    points : numpy.ndarray
        ``(N, 3)``.
    labels : numpy.ndarray, optional
        ``(N,)`` int link labels, written as vertex property ``label``.
    faces : numpy.ndarray, optional
        ``(F, 3)`` triangle indices.
    binary : bool
        Binary little-endian (default) or ASCII.
    """
    pts = np.asarray(points, np.float32)
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
            f"element vertex {len(pts)}", "property float x", "property float y",
            "property float z"]
    if labels is not None:
        head.append("property int label")
    if faces is not None:
        head += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    head.append("end_header")
    text = ("\n".join(head) + "\n").encode("ascii")
    if binary:
        fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
        if labels is not None:
            fields.append(("label", "<i4"))
        v = np.empty(len(pts), dtype=fields)
        v["x"], v["y"], v["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
        if labels is not None:
            v["label"] = labels
        body = v.tobytes()
        if faces is not None:
            f = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
            f["n"], f["i"] = 3, faces
            body += f.tobytes()
    else:
        lines = []
        for i, p in enumerate(pts):
            row = f"{p[0]:.7g} {p[1]:.7g} {p[2]:.7g}"
            lines.append(row + (f" {int(labels[i])}" if labels is not None else ""))
        if faces is not None:
            lines += [f"3 {a} {b} {c}" for a, b, c in np.asarray(faces)]
        body = ("\n".join(lines) + "\n").encode("ascii")
    write_atomic(path, text + body)


def read_npz_arrays(path, required=()):
    """Read every array of an NPZ file (never unpickling), with clear errors.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    required : tuple of str
        Array names that must be present.

    Returns
    -------
    dict
        Name -> array.
    """
    _check_size(path)
    where = str(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise HandRigError("contains pickled (object) arrays; refusing to unpickle",
                               where=where) from None
        raise HandRigError(f"not a readable NPZ file: {exc}", where=where) from None
    except (zipfile.BadZipFile, OSError, EOFError, KeyError) as exc:
        raise HandRigError(f"corrupt or truncated NPZ file: {exc}", where=where) from None
    missing = [k for k in required if k not in out]
    if missing:
        raise HandRigError(f"missing array {missing[0]!r}", where=where)
    return out
