"""Safe JSON reading and atomic writing shared by every file format."""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import secrets
import socket
from pathlib import Path

from .errors import HandRigError

#: Refuse JSON files larger than this (bytes): no hand_rig file comes near it.
MAX_JSON_BYTES = 64 * 1024 * 1024


def read_json(path, max_bytes=MAX_JSON_BYTES):
    """Read a JSON file with errors that name the file.

    Parameters
    ----------
    path : str or os.PathLike
        File to read.
    max_bytes : int
        Files above this size are refused before being read.

    Returns
    -------
    object
        The parsed document.

    Raises
    ------
    HandRigError
        Missing, empty, too large, or not JSON.
    """
    text = read_text(path, max_bytes)
    if not text:
        raise HandRigError("file is empty", where=str(path))
    return loads_json(text, where=str(path))


def read_text(path, max_bytes, encoding="utf-8"):
    """Read a text file with errors that name the file; refuse it above ``max_bytes``.

    Parameters
    ----------
    path : str or os.PathLike
        File to read.
    max_bytes : int
        Files above this size are refused before being read.
    encoding : str
        Text encoding (``"utf-8-sig"`` also accepts a byte-order mark).

    Returns
    -------
    str
        The content (may be empty).

    Raises
    ------
    HandRigError
        Missing, unreadable, too large, or not text in ``encoding``.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise HandRigError(f"cannot read file: {exc.strerror}", where=str(path)) from None
    if size > max_bytes:
        raise HandRigError(f"file is {size} bytes; refusing files over {max_bytes} bytes",
                           where=str(path))
    try:
        return path.read_text(encoding=encoding)
    except UnicodeDecodeError:
        raise HandRigError("not a UTF-8 text file", where=str(path)) from None
    except OSError as exc:
        raise HandRigError(f"cannot read file: {exc.strerror}", where=str(path)) from None


def loads_json(text, where=None):
    """Parse JSON text; non-finite literals (NaN, Infinity) are refused.

    Parameters
    ----------
    text : str
        JSON document.
    where : str, optional
        Name used in error messages.

    Returns
    -------
    object
    """
    if not text.strip():
        raise HandRigError("document is empty", where=where)

    def _no_constants(name):
        raise HandRigError(f"{name} is not a valid JSON number", where=where)

    try:
        return json.loads(text, parse_constant=_no_constants)
    except json.JSONDecodeError as exc:
        raise HandRigError(f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}",
                           where=where) from None


#: ``[pid, token]``: the per-process part of temporary names (made again after a fork).
_TMP_TOKEN = [None, ""]
_TMP_COUNT = itertools.count()


def temp_name(path):
    """A fresh temporary name beside ``path``: ``.STEM.HOST-PID-RANDOM-N.tmp.EXT``.

    Unique across processes and machines sharing a folder (host name, process id, a
    random token per process and a counter), without creating the file (``mkstemp``
    costs a quarter of a millisecond per file on the dataset's hot path). Dataset resume
    finds a killed run's leftovers by the leading dot and ``.tmp``.

    Parameters
    ----------
    path : str or os.PathLike
        The destination.

    Returns
    -------
    str
    """
    folder, name = os.path.split(os.fspath(path))
    stem, ext = os.path.splitext(name)
    pid = os.getpid()
    if _TMP_TOKEN[0] != pid:
        _TMP_TOKEN[:] = [pid, f"{socket.gethostname()}-{pid}-{secrets.token_hex(4)}"]
    return os.path.join(folder, f".{stem}.{_TMP_TOKEN[1]}-{next(_TMP_COUNT)}.tmp{ext}")


@contextlib.contextmanager
def replacing(path, tmp):
    """Context: the body writes ``tmp``; then it is renamed onto ``path``, or removed.

    A reader (or a crash) never sees a partial ``path``: either the old content or the
    new one. If the body (or the rename) fails, ``tmp`` is removed and the error raised.

    Parameters
    ----------
    path, tmp : str or os.PathLike
        Destination and temporary file (same folder: :func:`temp_name`).

    Yields
    ------
    str or os.PathLike
        ``tmp``.
    """
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_atomic(path, data, durable=True):
    """Write bytes or text to ``path`` through a temporary file and a rename.

    A reader (or a crash) never sees a partial file: either the old content or the
    new one exists (:func:`replacing`). The temporary is :func:`temp_name`, created
    exclusively, with the mode a plain ``open()`` gives.

    Parameters
    ----------
    path : str or os.PathLike
        Destination.
    data : bytes or str
        Content; text is encoded as UTF-8.
    durable : bool
        ``fsync`` before the rename, so the new content survives a power loss too.
    """
    if isinstance(data, str):
        data = data.encode("utf-8")
    tmp = temp_name(path)
    with replacing(path, tmp), open(tmp, "xb") as fh:
        fh.write(data)
        if durable:
            fh.flush()
            os.fsync(fh.fileno())


def write_json(path, obj, indent=2):
    """Write ``obj`` as JSON atomically (see :func:`write_atomic`).

    Parameters
    ----------
    path : str or os.PathLike
        Destination.
    obj : object
        JSON-serialisable document.
    indent : int or None
        Indentation; ``None`` for compact output.
    """
    write_atomic(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")
