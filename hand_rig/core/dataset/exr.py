"""A small reader for uncompressed OpenEXR scanline files (pure numpy).

Blender writes the depth pass as a (multi-layer) OpenEXR file. hand_rig writes it
with ``exr_codec = 'NONE'`` so that it can be read back here without an OpenEXR
library: the visibility of each keypoint is tested against this depth.
"""

from __future__ import annotations

import struct

import numpy as np

from ..errors import HandRigError

_MAGIC = 20000630
_PIXEL_DTYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}


def _cstr(buf, pos, where):
    end = buf.find(b"\0", pos)
    if end < 0:
        raise HandRigError("truncated OpenEXR header", where=where)
    return buf[pos:end].decode("latin-1"), end + 1


def _attributes(buf, pos, where):
    attrs = {}
    while True:
        name, pos = _cstr(buf, pos, where)
        if not name:
            return attrs, pos
        typ, pos = _cstr(buf, pos, where)
        (size,) = struct.unpack_from("<i", buf, pos)
        pos += 4
        attrs[name] = (typ, buf[pos:pos + size])
        pos += size


def _headers(buf, where):
    """Part headers (one, or several for a multi-part file) and the end position."""
    if len(buf) < 8 or struct.unpack_from("<i", buf, 0)[0] != _MAGIC:
        raise HandRigError("not an OpenEXR file", where=where)
    version = struct.unpack_from("<i", buf, 4)[0]
    if version & 0xA00:  # tiled single part (0x200) or deep data (0x800)
        raise HandRigError("only scanline OpenEXR files are supported", where=where)
    if not version & 0x1000:
        attrs, pos = _attributes(buf, 8, where)
        return [attrs], pos, False
    parts, pos = [], 8
    while buf[pos:pos + 1] != b"\0":
        attrs, pos = _attributes(buf, pos, where)
        parts.append(attrs)
    return parts, pos + 1, True


def _channels(raw):
    out, pos = [], 0
    while raw[pos:pos + 1] != b"\0":
        end = raw.index(b"\0", pos)
        name = raw[pos:end].decode("latin-1")
        pixel_type, _, _, xs, ys = struct.unpack_from("<iB3sii", raw, end + 1)
        out.append((name, pixel_type, xs, ys))
        pos = end + 1 + 16
    return out


def read_exr(path, channels=None):
    """Read the channels of an uncompressed scanline OpenEXR file.

    Parameters
    ----------
    path : str or os.PathLike
        The file (written by Blender with ``exr_codec = 'NONE'``).
    channels : collection of str, optional
        Only these channels (default: all).

    Returns
    -------
    dict of str to numpy.ndarray
        Channel name (e.g. ``"ViewLayer.Depth.Z"``) -> float32 array of shape
        ``(H, W)``, row 0 at the top of the image.

    Raises
    ------
    HandRigError
        Not an OpenEXR file, compressed, tiled, or truncated.
    """
    where = str(path)
    try:
        with open(path, "rb") as fh:
            buf = fh.read()
    except OSError as exc:
        raise HandRigError(f"cannot read file: {exc.strerror}", where=where) from None
    parts, pos, multi = _headers(buf, where)
    out = {}
    tables = []
    for attrs in parts:
        if attrs.get("compression", ("", b"\x00"))[1][:1] != b"\x00":
            raise HandRigError("compressed OpenEXR files are not supported (write them with "
                               "exr_codec='NONE')", where=where)
        if "channels" not in attrs or "dataWindow" not in attrs:
            raise HandRigError("OpenEXR header lacks channels or dataWindow", where=where)
        if attrs.get("type", ("", b"scanlineimage"))[1].rstrip(b"\0") != b"scanlineimage":
            raise HandRigError("only scanline OpenEXR parts are supported", where=where)
        x0, y0, x1, y1 = struct.unpack("<iiii", attrs["dataWindow"][1][:16])
        chans = sorted(_channels(attrs["channels"][1]), key=lambda c: c[0])
        width, height = x1 - x0 + 1, y1 - y0 + 1
        if width <= 0 or height <= 0 or any(c[2] != 1 or c[3] != 1 for c in chans):
            raise HandRigError("unsupported OpenEXR data window or channel sampling",
                               where=where)
        offsets = np.frombuffer(buf, dtype="<u8", count=height, offset=pos)
        pos += 8 * height
        tables.append((offsets, chans, width, height, y0))
    for offsets, chans, width, height, y0 in tables:
        want = [(i, name) for i, (name, *_) in enumerate(chans)
                if channels is None or name in channels]
        planes = {name: np.empty((height, width), np.float32) for _, name in want}
        row_dtype = np.dtype([(f"c{i}", _PIXEL_DTYPES[t], (width,)) for i, (_, t, _, _) in
                              enumerate(chans)])
        head = 12 if multi else 8
        stride = head + row_dtype.itemsize
        first = int(offsets[0]) if height else 0
        if (height and np.array_equal(offsets, first + stride * np.arange(height, dtype="<u8"))
                and first + stride * height <= len(buf)):
            # The usual layout: scanlines in order, back to back: one array view.
            block = np.dtype([("head", "<i4", (head // 4,)), ("rows", row_dtype)])
            arr = np.frombuffer(buf, dtype=block, count=height, offset=first)
            ys = arr["head"][:, -2] - y0
            if (arr["head"][:, -1] != row_dtype.itemsize).any() or not np.array_equal(
                    np.sort(ys), np.arange(height)):
                raise HandRigError("truncated or inconsistent OpenEXR scanline", where=where)
            for i, name in want:
                planes[name][ys] = arr["rows"][f"c{i}"]
            out.update(planes)
            continue
        for off in offsets:
            off = int(off)
            if off + head > len(buf):
                raise HandRigError("truncated OpenEXR file", where=where)
            y, size = struct.unpack_from("<ii", buf, off + head - 8)
            if (size != row_dtype.itemsize or off + head + size > len(buf)
                    or not y0 <= y < y0 + height):
                raise HandRigError("truncated or inconsistent OpenEXR scanline", where=where)
            row = np.frombuffer(buf, dtype=row_dtype, count=1, offset=off + head)[0]
            for i, name in want:
                planes[name][y - y0] = row[f"c{i}"]
        out.update(planes)
    return out
