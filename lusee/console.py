"""Logging and progress for the command line (and for anyone driving the toolkit).

Library code never prints: every module logs through
``logging.getLogger(__name__)`` (``lusee_geom.*``, ``sim.*``, ``viz.*``,
``lusee.*``), and long work reports through :func:`progress_bar`.
:func:`configure_logging` is what ``lusee -q`` / ``lusee -v`` call: it sends
those loggers' records to stderr at the chosen level. Results meant to be read
(tables printed by a command, ``wrote FILE``) stay on stdout.

Progress: on a terminal, a tqdm bar on stderr; when stderr is not a terminal
(a piped or logged run), log lines from the ``lusee.progress`` logger
instead, at most one every :data:`PROGRESS_LOG_INTERVAL_S` for steps and one per
stage, so a piped run is never silent for long.
"""

from __future__ import annotations

import logging
import sys
import time
from typing import Any

__all__ = [
    "LOGGERS",
    "PROGRESS_LOG_INTERVAL_S",
    "LogProgress",
    "configure_logging",
    "process_started",
    "progress_bar",
    "progress_enabled",
    "reset_logging",
]

#: The toolkit's top-level loggers (one per package).
LOGGERS: tuple[str, ...] = ("lusee", "lusee_geom", "lusee_sim", "lusee_viz", "py.warnings")

#: Least time between two progress log lines of one task (piped runs) [s].
PROGRESS_LOG_INTERVAL_S = 10.0

_state: dict[str, Any] = {"handler": None, "progress": True}


class _Formatter(logging.Formatter):
    """``PREFIX: message`` for information, ``PREFIX: warning: message`` above it."""

    def __init__(self, prefix: str, verbose: bool) -> None:
        super().__init__()
        self.prefix = prefix
        self.verbose = verbose

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        if record.exc_info and self.verbose:
            text += "\n" + self.formatException(record.exc_info)
        where = f" [{record.name}]" if self.verbose else ""
        if record.levelno >= logging.WARNING:
            return f"{self.prefix}: {record.levelname.lower()}{where}: {text}"
        return f"{self.prefix}{where}: {text}"


def configure_logging(verbosity: int = 0, *, prefix: str = "lusee", stream: Any = None) -> None:
    """Send the toolkit's log records to ``stream`` (stderr) at the level of ``verbosity``.

    Parameters
    ----------
    verbosity : int
        ``-1`` (``-q``): warnings and errors only, no progress bars; ``0``:
        information too (progress lines in piped runs); ``1`` or more (``-v``):
        debug records as well, each with its logger's name.
    prefix : str
        Start of every line (``lusee run``).
    stream : file-like, optional
        Where the lines go (default: the current ``sys.stderr``).

    Calling it again replaces the handler it installed before.
    """
    reset_logging()
    level = logging.WARNING if verbosity < 0 else logging.INFO if verbosity == 0 else logging.DEBUG
    handler = logging.StreamHandler(sys.stderr if stream is None else stream)
    handler.setFormatter(_Formatter(prefix, verbosity > 0))
    handler.setLevel(level)
    for name in LOGGERS:
        logger = logging.getLogger(name)
        logger.addHandler(handler)
        logger.setLevel(level)
    logging.captureWarnings(True)
    _state["handler"] = handler
    _state["progress"] = verbosity >= 0


def reset_logging() -> None:
    """Remove the handler :func:`configure_logging` installed (and its levels)."""
    handler = _state["handler"]
    if handler is not None:
        for name in LOGGERS:
            logger = logging.getLogger(name)
            logger.removeHandler(handler)
            logger.setLevel(logging.NOTSET)
        logging.captureWarnings(False)
    _state["handler"] = None
    _state["progress"] = True


def process_started() -> float:
    """``time.perf_counter()`` at the start of this process (interpreter start-up and
    every import included), so printed totals are what the user waited; on systems
    without ``/proc`` (or if it cannot be read), now."""
    import os

    now = time.perf_counter()
    try:
        with open(f"/proc/{os.getpid()}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        start_s = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22: start after boot
        age_s = time.clock_gettime(time.CLOCK_BOOTTIME) - start_s
    except (OSError, ValueError, IndexError, AttributeError):
        return now
    return now - age_s if 0.0 <= age_s < 86400.0 else now


def progress_enabled() -> bool:
    """False after ``configure_logging(-1)`` (``lusee -q``)."""
    return bool(_state["progress"])


def _stderr_is_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


class LogProgress:
    """A progress reporter with tqdm's ``update``/``close`` that writes log lines.

    Lines go to the ``lusee.progress`` logger at INFO: one per update when
    ``unit`` is ``"stage"``, otherwise at most one every ``interval_s`` plus the
    last one.
    """

    def __init__(
        self,
        total: int,
        desc: str,
        unit: str = "step",
        interval_s: float = PROGRESS_LOG_INTERVAL_S,
    ) -> None:
        self.total = int(total)
        self.desc = desc
        self.unit = unit
        self.interval_s = float(interval_s)
        self.n = 0
        self.postfix = ""
        self._t0 = time.perf_counter()
        self._last = self._t0
        self._log = logging.getLogger("lusee.progress")

    def set_postfix_str(self, text: str) -> None:
        """What is being worked on (a stage name)."""
        self.postfix = str(text)

    def update(self, n: int = 1) -> None:
        """``n`` more units done; log a line when due."""
        self.n += int(n)
        now = time.perf_counter()
        due = self.unit == "stage" or self.n >= self.total or now - self._last >= self.interval_s
        if not due:
            return
        self._last = now
        elapsed = now - self._t0
        if self.unit == "stage":
            name = f" {self.postfix}" if self.postfix else ""
            self._log.info("stage %d/%d%s done, %.1f s", self.n, self.total, name, elapsed)
            return
        pct = 100.0 * self.n / self.total if self.total else 100.0
        self._log.info(
            "%s: %d/%d %ss (%.0f %%), %.1f s",
            self.desc,
            self.n,
            self.total,
            self.unit,
            pct,
            elapsed,
        )

    def close(self) -> None:
        """Nothing to clear (log lines stay)."""


def progress_bar(total: int, desc: str, unit: str = "step") -> Any:
    """Progress of ``total`` units: a tqdm bar on a terminal, log lines otherwise.

    Parameters
    ----------
    total : int
        Number of units (steps, stages) the work takes.
    desc : str
        What is being done, e.g. ``"shadows (exact)"``.
    unit : str
        ``"step"`` (log lines throttled) or ``"stage"`` (a line per stage).

    Returns
    -------
    tqdm.tqdm or LogProgress
        Anything with ``update(n)``, ``set_postfix_str(text)`` and ``close()``.
        Disabled (a tqdm that draws nothing) after ``lusee -q``.
    """
    from tqdm.auto import tqdm

    if not progress_enabled():
        return tqdm(total=total, desc=desc, unit=unit, disable=True)
    if _stderr_is_terminal():
        return tqdm(total=total, desc=desc, unit=unit, leave=False)
    return LogProgress(total, desc, unit)
