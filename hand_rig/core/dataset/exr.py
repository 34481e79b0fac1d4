"""A small reader for uncompressed OpenEXR scanline files (pure numpy).

Blender writes the depth pass as a (multi-layer) OpenEXR file. hand_rig writes it
with ``exr_codec = 'NONE'`` so that it can be read back here without an OpenEXR
library: the visibility of each keypoint is tested against this depth.
"""

from __future__ import annotations

import mmap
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


def _parts(buf, where):
    """Checked parts of an uncompressed scanline file.

    Returns
    -------
    list of tuple
        Per part ``(table_pos, chans, width, height, y0)``: the position of its line
        offset table, its channels ``(name, pixel_type, xs, ys)`` in file order (sorted by
        name), its data window size and first row.
    bool
        Multi-part file (chunks carry a part number).
    """
    parts, pos, multi = _headers(buf, where)
    out = []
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
        if any(c[1] not in _PIXEL_DTYPES for c in chans):
            raise HandRigError("unknown OpenEXR pixel type", where=where)
        out.append((pos, chans, width, height, y0))
        pos += 8 * height
    if pos > len(buf):
        raise HandRigError("truncated OpenEXR file", where=where)
    return out, multi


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

    See Also
    --------
    read_exr_pixels : a few pixels of one channel, without reading the whole file.
    """
    where = str(path)
    try:
        with open(path, "rb") as fh:
            buf = fh.read()
    except OSError as exc:
        raise HandRigError(f"cannot read file: {exc.strerror}", where=where) from None
    parts, multi = _parts(buf, where)
    out = {}
    for table_pos, chans, width, height, y0 in parts:
        offsets = np.frombuffer(buf, dtype="<u8", count=height, offset=table_pos)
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


_STRUCT = {0: "<I", 1: "<e", 2: "<f"}


def read_exr_pixels(path, channel, rows, cols):
    """Read a few pixels of one channel of an uncompressed scanline OpenEXR file.

    The file is memory-mapped and only its header, the offsets of the rows asked for and
    the pixels themselves are read (the keypoint visibility test needs 21 depth values of
    a whole depth pass). The values are exactly those of :func:`read_exr` at
    ``[rows, cols]``, and the same checks apply to every row read.

    Parameters
    ----------
    path : str or os.PathLike
        The file (written by Blender with ``exr_codec = 'NONE'``).
    channel : str
        Channel name, e.g. ``"ViewLayer.Depth.Z"``.
    rows, cols : array_like of int
        Pixel positions, row 0 at the top of the data window; same shape.

    Returns
    -------
    numpy.ndarray
        float32, the shape of ``rows``.

    Raises
    ------
    HandRigError
        Not an OpenEXR file, compressed, tiled, truncated, no such channel, or a pixel
        outside the data window.
    """
    where = str(path)
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    if rows.shape != cols.shape:
        raise ValueError("rows and cols must have the same shape")
    try:
        with open(path, "rb") as fh:
            try:
                buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
            except ValueError:  # an empty file cannot be mapped
                buf = b""
    except OSError as exc:
        raise HandRigError(f"cannot read file: {exc.strerror}", where=where) from None
    try:
        return _pixels(buf, where, channel, rows, cols)
    finally:
        if isinstance(buf, mmap.mmap):
            buf.close()


def _pixels(buf, where, channel, rows, cols):
    parts, multi = _parts(buf, where)
    part = next((p for p in parts if any(c[0] == channel for c in p[1])), None)
    if part is None:
        raise HandRigError(f"no channel {channel!r} in the OpenEXR file", where=where)
    table_pos, chans, width, height, y0 = part
    names = [c[0] for c in chans]
    if rows.size and (rows.min() < 0 or rows.max() >= height or cols.min() < 0
                      or cols.max() >= width):
        raise HandRigError(f"pixel outside the {width} x {height} OpenEXR data window",
                           where=where)
    k = names.index(channel)
    row_size = width * sum(_PIXEL_DTYPES[c[1]].itemsize for c in chans)
    before = width * sum(_PIXEL_DTYPES[c[1]].itemsize for c in chans[:k])
    fmt = _STRUCT[chans[k][1]]
    item = _PIXEL_DTYPES[chans[k][1]].itemsize
    head = 12 if multi else 8
    values = []
    starts = {}
    for r, c in zip(rows.reshape(-1).tolist(), cols.reshape(-1).tolist()):
        start = starts.get(r)
        if start is None:
            (off,) = struct.unpack_from("<Q", buf, table_pos + 8 * r)
            if off + head + row_size > len(buf):
                raise HandRigError("truncated OpenEXR file", where=where)
            y, size = struct.unpack_from("<ii", buf, off + head - 8)
            if size != row_size or y != y0 + r:
                raise HandRigError("truncated or inconsistent OpenEXR scanline", where=where)
            start = starts[r] = off + head + before
        values.append(struct.unpack_from(fmt, buf, start + item * c)[0])
    # Through the file's own type, so the cast to float32 is read_exr's.
    return np.asarray(values, dtype=_PIXEL_DTYPES[chans[k][1]]).astype(np.float32).reshape(
        rows.shape)
