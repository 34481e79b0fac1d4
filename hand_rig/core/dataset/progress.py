"""A dependency-free progress bar (rate and ETA) and the process's resident memory."""

from __future__ import annotations

import os
import time


def rss_mb():
    """Resident set size of this process in MB (Linux ``/proc``; else peak RSS).

    Returns
    -------
    float
    """
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def _hms(seconds):
    seconds = int(max(0, seconds))
    return f"{seconds // 3600:d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class Progress:
    """Progress bar with rate and ETA written to a text stream.

    On a terminal the bar redraws in place (at most 10 times a second); elsewhere
    (logs, CI) it writes one line every ``interval_s`` seconds and at the end.

    Parameters
    ----------
    total : int
        Number of steps.
    stream : file-like or None
        Where to write (the CLI passes ``sys.stderr``); ``None`` disables output.
    label : str
        Prefix of each line.
    interval_s : float
        Seconds between lines when the stream is not a terminal.
    """

    def __init__(self, total, stream=None, label="", interval_s=5.0):
        self.total = max(0, int(total))
        self.stream = stream
        self.label = label
        self.done = 0
        self.extra = ""
        self._t0 = time.monotonic()
        self._last = 0.0
        self._shown = -1
        self._tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self._interval = 0.1 if self._tty else interval_s

    def line(self):
        """The current status text, e.g. ``render [####----] 40/100 3.2/s ETA 0:00:19``."""
        el = time.monotonic() - self._t0
        rate = self.done / el if el > 0 else 0.0
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(24 * frac) + "-" * (24 - int(24 * frac))
        eta = _hms((self.total - self.done) / rate) if rate > 0 else "?"
        text = f"{self.label} [{bar}] {self.done}/{self.total} {rate:.2f}/s ETA {eta}"
        return f"{text} {self.extra}".rstrip()

    def update(self, n=1, extra=None):
        """Advance by ``n`` steps and redraw if it is time.

        Parameters
        ----------
        n : int
        extra : str, optional
            Appended to the line (e.g. memory).
        """
        self.done += n
        if extra is not None:
            self.extra = extra
        now = time.monotonic()
        if self.stream is not None and (now - self._last >= self._interval
                                        or self.done >= self.total):
            self._last = now
            self._write()

    def _write(self):
        self._shown = self.done
        if self._tty:
            self.stream.write("\r" + self.line() + "\x1b[K")
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self):
        """Write the final line."""
        if self.stream is not None:
            if self._shown != self.done:
                self._write()
            if self._tty:
                self.stream.write("\n")
            self.stream.flush()
