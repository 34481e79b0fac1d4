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


def _header(buf, where):
    if len(buf) < 8 or struct.unpack_from("<i", buf, 0)[0] != _MAGIC:
        raise HandRigError("not an OpenEXR file", where=where)
    version = struct.unpack_from("<i", buf, 4)[0]
    if version & 0x1200:  # tiled (0x200) or multi-part (0x1000)
        raise HandRigError("only single-part scanline OpenEXR files are supported", where=where)
    pos, attrs = 8, {}
    while True:
        name, pos = _cstr(buf, pos, where)
        if not name:
            return attrs, pos
        typ, pos = _cstr(buf, pos, where)
        (size,) = struct.unpack_from("<i", buf, pos)
        pos += 4
        attrs[name] = (typ, buf[pos:pos + size])
        pos += size


def _channels(raw):
    out, pos = [], 0
    while raw[pos:pos + 1] != b"\0":
        end = raw.index(b"\0", pos)
        name = raw[pos:end].decode("latin-1")
        pixel_type, _, _, xs, ys = struct.unpack_from("<iB3sii", raw, end + 1)
        out.append((name, pixel_type, xs, ys))
        pos = end + 1 + 16
    return out


def read_exr(path):
    """Read every channel of an uncompressed scanline OpenEXR file.

    Parameters
    ----------
    path : str or os.PathLike
        The file (written by Blender with ``exr_codec = 'NONE'``).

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
    attrs, pos = _header(buf, where)
    if attrs.get("compression", ("", b"\x00"))[1][:1] != b"\x00":
        raise HandRigError("compressed OpenEXR files are not supported (write them with "
                           "exr_codec='NONE')", where=where)
    if "channels" not in attrs or "dataWindow" not in attrs:
        raise HandRigError("OpenEXR header lacks channels or dataWindow", where=where)
    chans = sorted(_channels(attrs["channels"][1]), key=lambda c: c[0])
    x0, y0, x1, y1 = struct.unpack("<iiii", attrs["dataWindow"][1][:16])
    width, height = x1 - x0 + 1, y1 - y0 + 1
    if width <= 0 or height <= 0 or any(c[2] != 1 or c[3] != 1 for c in chans):
        raise HandRigError("unsupported OpenEXR data window or channel sampling", where=where)
    offsets = np.frombuffer(buf, dtype="<u8", count=height, offset=pos)
    out = {name: np.empty((height, width), np.float32) for name, *_ in chans}
    row_dtype = np.dtype([(f"c{i}", _PIXEL_DTYPES[t], (width,)) for i, (_, t, _, _) in
                          enumerate(chans)])
    for off in offsets:
        off = int(off)
        if off + 8 > len(buf):
            raise HandRigError("truncated OpenEXR file", where=where)
        y, size = struct.unpack_from("<ii", buf, off)
        if size != row_dtype.itemsize or off + 8 + size > len(buf) or not y0 <= y <= y1:
            raise HandRigError("truncated or inconsistent OpenEXR scanline", where=where)
        row = np.frombuffer(buf, dtype=row_dtype, count=1, offset=off + 8)[0]
        for i, (name, *_) in enumerate(chans):
            out[name][y - y0] = row[f"c{i}"]
    return out
