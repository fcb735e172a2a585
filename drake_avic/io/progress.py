"""Progress and log lines: a tqdm bar on a terminal, periodic plain lines in a log.

`Progress` follows a count towards a total (a trial's simulated seconds, a run's trials). On a
terminal it is a tqdm bar; elsewhere (a pipe, a log file, CI) it logs a plain line at INFO
every `every_fraction` of the total (at most one every `min_s` wall seconds), at least one
every `every_s` wall seconds, and one at the end, so that a long run shows it is alive in any log.

`configure_logging` is the command line's setup of the package's loggers (`drake_avic.*`):
plain messages on stderr, written through tqdm so that a line never breaks a bar.
"""
from __future__ import annotations

import logging
import sys
import time

from tqdm import tqdm

PACKAGE_LOGGER = "drake_avic"
_LEVELS = {-1: logging.WARNING, 0: logging.INFO, 1: logging.DEBUG}


class _TqdmHandler(logging.Handler):
    """Each record on the stderr of the moment (so pytest's capture sees it), above any bar."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.format(record), file=sys.stderr)
            sys.stderr.flush()
        except Exception:      # logging's contract: a handler reports its own failure
            self.handleError(record)


class _PlainFormatter(logging.Formatter):
    """The message alone; a warning or an error as `drake-avic: warning: message`."""

    def format(self, record: logging.LogRecord) -> str:
        message = super().format(record)
        if record.levelno >= logging.WARNING:
            return f"drake-avic: {record.levelname.lower()}: {message}"
        return message


def configure_logging(verbosity: int = 0) -> None:
    """The package's loggers to stderr, plain: `verbosity` -1 warnings only (-q), 0 info
    (the default), 1 debug (-v). Calling it again replaces the earlier setup."""
    logger = logging.getLogger(PACKAGE_LOGGER)
    for handler in [h for h in logger.handlers if isinstance(h, _TqdmHandler)]:
        logger.removeHandler(handler)
    handler = _TqdmHandler()
    handler.setFormatter(_PlainFormatter("%(message)s"))
    logger.addHandler(handler)
    logger.setLevel(_LEVELS[max(-1, min(1, verbosity))])
    # Records still reach the root logger's handlers (pytest's caplog, a host application's); a
    # root handler that prints (logging.basicConfig) would show each line a second time.


class Progress:
    """A count `n` towards `total`, shown as a bar (`bar`) or as periodic lines on `logger`.

    `stats` follows the percentage (tqdm's `bar_format` fields), e.g. "{n:.2f}/{total:.2f} s"."""

    def __init__(self, total: float, desc: str, *, bar: bool, logger: logging.Logger, unit: str = "it",
                 stats: str = "{n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}]", leave: bool = True,
                 every_fraction: float = 0.1, min_s: float = 1.0, every_s: float = 10.0):
        self._desc, self._unit, self._logger = desc, unit, logger
        self._line_format = f"{{desc}}: {{percentage:3.0f}}% {stats}"
        self._every_fraction, self._min_s, self._every_s = every_fraction, min_s, every_s
        self._n, self._total = 0, total
        self._start = self._last_line_t = time.monotonic()
        self._last_line_n = 0
        self._bar = tqdm(total=total, desc=desc, unit=unit, leave=leave, file=sys.stderr, dynamic_ncols=True,
                         bar_format=f"{{desc}}: {{percentage:3.0f}}%|{{bar}}| {stats}") if bar else None

    @property
    def n(self) -> float:
        """The count so far."""
        return self._bar.n if self._bar is not None else self._n

    def set_total(self, total: float) -> None:
        """The total has moved (a re-timed trial ends earlier)."""
        self._total = total
        if self._bar is not None:
            self._bar.total = total
            self._bar.refresh()

    def update_to(self, n: float) -> None:
        """The count is now `n` (called often: cheap unless something is shown)."""
        if self._bar is not None:
            self._bar.update(n - self._bar.n)
            return
        self._n = n
        now = time.monotonic()
        waited = now - self._last_line_t
        if waited >= self._every_s or (waited >= self._min_s and n > self._last_line_n
                                       and n - self._last_line_n >= self._every_fraction * self._total):
            self._line(now)

    def close(self) -> None:
        """The end: the bar goes (or stays, `leave`), a last line unless one just told `n`."""
        if self._bar is not None:
            self._bar.close()
        elif self._n > self._last_line_n:
            self._line(time.monotonic())

    def _line(self, now: float) -> None:
        self._last_line_n, self._last_line_t = self._n, now
        self._logger.info(tqdm.format_meter(self._n, self._total, now - self._start, prefix=self._desc,
                                            unit=self._unit, bar_format=self._line_format))

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
