"""The progress convention of flutterlab and its terminal display.

Every long computation of the engine (continuation, identification, samplers, pseudo data, model
selection) reports progress through one callable ``progress(fraction, message)``: ``fraction`` in
[0, 1] is the part of the job done (of the current stage where a job has stages, e.g. one
identification iteration), ``message`` says what is being done.  The engine never draws anything;
the app shows a progress indicator, the command line a :class:`Progress`.

:class:`Progress` draws, on a terminal, a ``tqdm`` bar with the fraction, the rate (% per second),
the elapsed and the remaining time and the latest message; off a terminal (a log file, CI, a pipe)
it writes at most one plain line per 10 % of progress of each stage (``label: 40 % (12.3 s, about
18 s left): message``).  A stage is what the message names with its numbers left out, e.g.
``iteration 2: HBM runs 13/40`` belongs to the stage ``iteration 2: HBM runs``: the runs of an
identification iteration give at most 11 lines however many runs and batches there are.  Use it as a context manager::

    with Progress("continuation of rig-cfg1") as prog:
        Continuation(system, 8, progress=prog).run()
"""

from __future__ import annotations

import math
import re
import shutil
import sys
import time

__all__ = ["Progress", "null_progress"]


def null_progress(fraction: float, message: str = "") -> None:
    """A progress callback that shows nothing."""


class Progress:
    """Terminal display of ``progress(fraction, message)`` callbacks (see the module docstring).

    Parameters
    ----------
    label : str
        What the job is (the bar's description, the prefix of each plain line).
    stream : file, optional
        Where to draw (default ``sys.stderr``).
    tty : bool, optional
        Draw a live bar (True) or plain lines (False); default: whether ``stream`` is a terminal.
    enabled : bool
        False shows nothing at all.
    step : float
        Off a terminal, the fraction between two plain lines (default 0.1: at most one line per 10 %).
    """

    def __init__(self, label: str, stream=None, tty: bool | None = None, enabled: bool = True, step: float = 0.1):
        self.label = str(label)
        self.stream = sys.stderr if stream is None else stream
        if tty is None:
            isatty = getattr(self.stream, "isatty", None)
            tty = bool(isatty()) if callable(isatty) else False
        self.tty = bool(tty)
        self.enabled = bool(enabled)
        if not (0 < step <= 1):
            raise ValueError(f"step must be in (0, 1], got {step!r}")
        self.step = float(step)
        self.fraction = 0.0
        self.message = ""
        self.lines = 0            # plain lines written (off a terminal)
        self._bar = None
        self._buckets: dict = {}  # stage -> last 10 % bucket written (off a terminal)
        self._t0 = time.perf_counter()
        self._stage_t0 = self._t0
        self._stage_f0 = 0.0

    # ------------------------------------------------------------------ callback
    def __call__(self, fraction, message: str = "") -> None:
        if not self.enabled:
            return
        try:
            f = float(fraction)
        except (TypeError, ValueError):
            return
        if not math.isfinite(f):
            return
        f = min(max(f, 0.0), 1.0)
        message = str(message)
        new_stage = f < self.fraction - 1e-12
        if new_stage:  # a new stage starts from a smaller fraction: restart the clock of the estimate
            self._stage_t0, self._stage_f0 = time.perf_counter(), f
        self.fraction, self.message = f, message
        if self.tty:
            self._draw_bar(f, message, new_stage)
        else:
            self._draw_line(f, message, new_stage)

    def _draw_bar(self, f, message, new_stage):
        from tqdm import tqdm

        if self._bar is None or new_stage:
            if self._bar is not None:
                self._bar.close()
            width = shutil.get_terminal_size((100, 20)).columns or 100  # a pty may report 0 columns
            self._bar = tqdm(total=100.0, desc=self.label, file=self.stream, unit="%", ncols=min(max(width, 60), 160),
                             bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}, "
                                        "{rate_fmt}]{postfix}", leave=True, initial=100.0 * f, disable=False)
        self._bar.set_postfix_str(message[:60], refresh=False)
        self._bar.n = 100.0 * f
        self._bar.refresh()

    def _draw_line(self, f, message, new_stage):
        bucket = int(math.floor(f / self.step + 1e-9))
        stage = _stage(message)
        if bucket <= self._buckets.get(stage, -1):
            return
        self._buckets[stage] = bucket
        now = time.perf_counter()
        left = ""
        done = f - self._stage_f0
        if 0 < done and f < 1.0:
            rest = (now - self._stage_t0) * (1.0 - f) / done
            left = f", about {_duration(rest)} left"
        tail = f": {message}" if message else ""
        self.stream.write(f"{self.label}: {100 * f:.0f} % ({_duration(now - self._t0)}{left}){tail}\n")
        self.stream.flush()
        self.lines += 1

    # ------------------------------------------------------------------ end
    def close(self) -> None:
        """End the display (the bar stays on screen)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    # kept for the callers of the older command-line indicator
    done = close

    def write(self, text: str) -> None:
        """Write a line of text without breaking the bar."""
        if self._bar is not None:
            from tqdm import tqdm

            tqdm.write(text.rstrip("\n"), file=self.stream)
        else:
            self.stream.write(text if text.endswith("\n") else text + "\n")
            self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _stage(message: str) -> str:
    """The stage a message belongs to: up to its second ':', the numbers after the first ':' left out."""
    head, sep, rest = message.partition(":")
    rest = ":".join(rest.split(":")[:1])
    return head + sep + re.sub(r"[-+]?\d[\d.,/eE+-]*", "#", rest).strip()


def _duration(s: float) -> str:
    if s < 60:
        return f"{s:.1f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"
