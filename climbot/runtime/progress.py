"""The one progress display of long runs, through `logging`.

Every study says what it is doing through a `Progress`: one line per event, with the
seconds since the run began (`[   12.3 s] relaxation: ...`), or a bar with a count and
an estimate of the time left.  Where the lines go is the caller's choice:

* `progress=True` (the library's default): the logger `climbot.progress` at INFO.  The
  command line prints it on stderr; `--quiet` hides it and `--verbose` adds DEBUG.  A
  Python user who has not configured logging sees nothing, as with any library;
* a stream (a file, `io.StringIO`): the lines are written there directly;
* `None` or `False`: nothing.

Library warnings (a corrupt record set aside, a solve that ran out of time) go to the
logger `climbot` at WARNING, so they show even where progress is hidden.

A long phase (the plan's graph search and its transition catalogue, a schedule search's
candidates, a sweep's points, design's rounds, pareto's points) is a `Task` of its
`Progress`: `say.task(phase, total, workers)`, then `task.advance(msg)` per finished
item.  Each advance is one line, `[3/8] msg; phase 38 %, 4.1 s per item, ETA 21 s`, to
the same place as the other lines.  The estimate (`Eta`) is the items left times the
recent wall time per completed item, measured between completions (so several workers
are counted as they are: items finishing two at a time halve the time per item), and a
build before the first item is left out by `task.begin()`.

On top of the lines, the command line can draw a live bar (rich) on stderr:
`enable_bar(True)` (it does so when stderr is a terminal, or with --progress, and never
with --quiet).  The bar shows each open task's phase, count, rate and ETA; the lines
still print, above it.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections import deque

log = logging.getLogger("climbot")
"""The library's logger; the command line configures it (`configure_logging`)."""
progress_log = logging.getLogger("climbot.progress")


class Progress:
    """Where a run's progress lines go, and the clock they count from.

    Args:
        progress: True (the `climbot.progress` logger), a stream, None/False (silent), or
            a Progress (a sub-study's: its target, prefix and clock, counting from its
            start).
        elapsed: prefix each line with the seconds since the run began.
        prefix: text before each line (after the seconds).
        clock: seconds, monotonic (default `time.perf_counter`; a fake one in tests).
    """

    def __init__(self, progress=True, elapsed: bool = True, prefix: str = "", clock=None):
        parent = progress if isinstance(progress, Progress) else None
        if parent is not None:
            progress = parent.target
        self.target = progress
        self.elapsed = elapsed
        self.prefix = (parent.prefix if parent is not None else "") + prefix
        self.clock = clock or (parent.clock if parent is not None else time.perf_counter)
        self.t0 = parent.t0 if parent is not None else self.clock()

    def child(self, prefix: str) -> "Progress":
        """The same target and clock, each line after `prefix` (a sub-study's lines)."""
        return Progress(self, self.elapsed, prefix)

    def task(self, phase: str, total: int | None, workers: int = 1, unit: str = "item",
             window: int | None = None, bound: bool = False) -> "Task":
        """A phase of `total` items (None: not known) done on `workers` processes; its
        rate over the last `window` completions (`Eta`); `bound`: the total is only an
        upper bound (the ETA is shown as one, `ETA <= ...`)."""
        return Task(self, phase, total, workers, unit, window, bound)

    @property
    def silent(self) -> bool:
        return self.target is None or self.target is False

    def seconds(self) -> float:
        """Seconds since the run began."""
        return self.clock() - self.t0

    def __call__(self, msg: str) -> None:
        """One line of progress."""
        msg = self.prefix + msg
        self._emit(f"[{self.seconds():7.1f} s] {msg}" if self.elapsed else msg)

    def _emit(self, line: str) -> None:
        if self.silent:
            return
        if self.target is True:
            progress_log.info(line)
        else:
            print(line, file=self.target, flush=True)


def duration(seconds: float | None) -> str:
    """`42 s`, `3 min 05 s`, `1 h 02 min`; `?` when not known."""
    if seconds is None or not math.isfinite(seconds):
        return "?"
    seconds = max(0.0, seconds)
    if seconds < 100:
        return f"{seconds:.0f} s"
    minutes, sec = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f"{minutes} min {sec:02d} s"
    return f"{minutes // 60} h {minutes % 60:02d} min"


class Eta:
    """The rate and the time left of `total` items done on `concurrency` workers.

    The estimate is the items left times the recent wall time per completed item.  That
    time is measured between completions: over the last `window` completions once there
    are more than that (default max(4, 2 * concurrency), so that items finishing in
    batches of `concurrency` average out), and before that from `begin` (the start of
    the work, after any build) to the last completion, over the items done rounded up
    to whole batches of `concurrency` (the first ones ran side by side from the start,
    so the one that finishes first has companions about to finish).  The per-item solve time
    alone, or a mean from a start that includes a build, would count each item once per
    worker, or the build in every item.

    When each completion comes with the item's own duration on its worker (a sweep
    point's), the ETA is the work left instead: the items left times their recent
    mean duration, less the time the items in flight have already had (the workers'
    busy time less the finished items' durations), over the workers still busy.  Few
    items of unequal length (a 4-point sweep) are then not overestimated by the time
    the item in flight has already run.

    Args:
        total: items in all (None: not known; no ETA).
        concurrency: items worked on at once (the workers, at most the total).
        clock: seconds, monotonic (a fake one in tests).
    """

    def __init__(self, total: int | None, concurrency: int = 1, clock=time.perf_counter,
                 window: int | None = None):
        self.total = total
        self.concurrency = max(1, min(concurrency, total) if total else concurrency)
        self.clock = clock
        self.window = window or max(4, 2 * self.concurrency)
        self.times: deque = deque(maxlen=self.window + 1)
        self.durations: deque = deque(maxlen=self.window)
        self.timed = 0  # completions that came with their own duration
        self.done = 0
        self.begin(clock())

    def begin(self, t: float | None = None) -> None:
        """The work starts now (after a build, say): the first items count from here, and
        `concurrency` of them start."""
        self.start = self.clock() if t is None else t
        started = min(self.concurrency, self.total) if self.total else self.concurrency
        self._starts = [started, started * self.start]  # items begun, sum of their starts
        self._ends = [0, 0.0]  # items finished, sum of their ends
        self._worked = 0.0  # sum of the finished items' own durations

    def complete(self, n: int = 1, t: float | None = None,
                 duration: float | None = None) -> None:
        """`n` items finished at `t` (default now), each taking `duration` s of a
        worker's time if it is known (a worker's own clock)."""
        t = self.clock() if t is None else t
        for _ in range(n):
            self.times.append(t)
            self._ends[0] += 1
            self._ends[1] += t
            if self.total is None or self._starts[0] < self.total:
                self._starts[0] += 1  # the freed worker takes the next item
                self._starts[1] += t
            if duration is not None:
                self.durations.append(duration)
                self._worked += duration
                self.timed += 1
        self.done += n

    def in_flight(self, now: float) -> float:
        """Worker-seconds already spent on the items not finished: the workers' busy
        time since `begin` (each item from its start to now or its end) less the
        finished items' own durations."""
        busy = (self._starts[0] * now - self._starts[1]) - (self._ends[0] * now
                                                            - self._ends[1])
        return max(0.0, busy - self._worked)

    def per_item(self) -> float | None:
        """Recent wall seconds per completed item (None before the first)."""
        if not self.done:
            return None
        times = self.times
        if self.done > self.window:
            return (times[-1] - times[0]) / self.window
        batches = math.ceil(self.done / self.concurrency)  # begun side by side
        return (times[-1] - self.start) / (batches * self.concurrency)

    def rate(self) -> float | None:
        """Items per wall second, recently."""
        per = self.per_item()
        return None if per is None else (math.inf if per <= 0 else 1.0 / per)

    def eta(self, now: float | None = None) -> float | None:
        """Seconds left (never below 0; None without a total or before the first item).

        When every finished item came with its own duration: the work left (the items
        left times their recent mean duration, less what the items in flight have had
        already, `in_flight`) over the workers that still have an item.  Otherwise the
        items left times `per_item`, less the time since the last completion."""
        per = self.per_item()
        if per is None or self.total is None:
            return None
        items = max(0, self.total - self.done)
        if now is None:
            now = self.times[-1]
        if self.timed == self.done and self.durations:
            mean = sum(self.durations) / len(self.durations)
            work = items * mean - self.in_flight(now)
            return max(0.0, work / max(1, min(self.concurrency, items)))
        return max(0.0, items * per - (now - self.times[-1]))


class Task:
    """One phase of a run: a count, a rate and an ETA (`Eta`), as lines and on the bar.

    Made by `Progress.task`; `advance` per finished item, `close` at the end (or use it
    as a context manager)."""

    def __init__(self, say: Progress, phase: str, total: int | None, workers: int = 1,
                 unit: str = "item", window: int | None = None, bound: bool = False):
        self.say, self.phase, self.unit, self.bound = say, phase, unit, bound
        self.eta = Eta(total, workers, say.clock, window)
        self._bar = _Bar.open(self) if not say.silent else None

    @property
    def total(self) -> int | None:
        return self.eta.total

    @property
    def done(self) -> int:
        return self.eta.done

    def begin(self) -> None:
        """The work starts now (what came before, a build, is not counted)."""
        self.eta.begin()

    def set_total(self, total: int | None) -> None:
        """A bound that changed (a search's frontier, say)."""
        self.eta.total = total
        _Bar.update(self)

    def counts(self) -> str:
        """`38 %, 4.1 s per item, ETA 21 s` (what is known of it)."""
        done, total = self.done, self.total
        parts = [f"{100 * done / total:.0f} %"] if total else []
        per = self.eta.per_item()
        if per is not None:
            parts.append(f"{per:.1f} s per {self.unit}")
        if total:
            parts.append(f"ETA {'<= ' if self.bound else ''}{duration(self.eta.eta())}")
        return ", ".join(parts)

    def advance(self, msg: str = "", n: int = 1, line: bool = True,
                duration: float | None = None) -> None:
        """`n` items finished: one line `[3/8] msg; phase 38 %, 4.1 s per item, ETA 21 s`
        (unless not `line`).  `duration`: each item's own seconds on its worker, if
        known (`Eta.eta` then credits the items in flight)."""
        self.eta.complete(n, duration=duration)
        if line:
            count = f"[{self.done}/{self.total}]" if self.total else f"[{self.done}]"
            self.say(f"{count} {msg + '; ' if msg else ''}{self.phase} {self.counts()}"
                     .rstrip())
        _Bar.update(self)

    def note(self, what: str) -> None:
        """Show `what` (an iteration count, say) beside the phase on the bar; no line."""
        _Bar.update(self, what)

    def close(self) -> None:
        _Bar.close(self)

    def __enter__(self) -> "Task":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Bar:
    """The live bar on stderr (rich), shared by every open task while it is enabled."""

    wanted = False
    stream = None
    live = None
    tasks: dict = {}

    @classmethod
    def open(cls, task: Task):
        if not cls.wanted:
            return None
        if cls.live is None:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
            from rich.progress import Progress as RichProgress
            from rich.progress import ProgressColumn
            from rich.text import Text

            class Left(ProgressColumn):
                """The task's ETA, counting down between its completions."""

                def render(self, shown):
                    ours = shown.fields.get("ours")
                    eta = ours.eta.eta(ours.eta.clock()) if ours is not None else None
                    bound = "<= " if ours is not None and ours.bound else ""
                    return Text(f"ETA {bound}{duration(eta)}")

            console = Console(file=cls.stream or sys.stderr, force_terminal=True)
            cls.live = RichProgress(
                TextColumn("{task.description}"), BarColumn(bar_width=20), MofNCompleteColumn(),
                TextColumn("{task.fields[rate]}"), Left(), TimeElapsedColumn(),
                console=console, transient=True, redirect_stdout=False,
                redirect_stderr=False)  # the lines go above it through `line`
            cls.live.start()
        ident = cls.live.add_task(task.say.prefix + task.phase, total=task.total, rate="",
                                  ours=task)
        cls.tasks[id(task)] = ident
        return ident

    @classmethod
    def update(cls, task: Task, note: str = "") -> None:
        ident = cls.tasks.get(id(task))
        if cls.live is None or ident is None:
            return
        per = task.eta.per_item()
        cls.live.update(ident, completed=task.done, total=task.total,
                        description=task.say.prefix + task.phase
                        + (f" ({note})" if note else ""),
                        rate="" if per is None else f"{per:.1f} s/{task.unit}", refresh=True)

    @classmethod
    def close(cls, task: Task) -> None:
        ident = cls.tasks.pop(id(task), None)
        if cls.live is not None and ident is not None:
            cls.live.remove_task(ident)
        if cls.live is not None and not cls.tasks:
            cls.stop()

    @classmethod
    def line(cls, text: str) -> bool:
        """Print a line above the bar, whole (not wrapped, no markup); False when no bar
        is drawn."""
        if cls.live is None:
            return False
        cls.live.console.print(text, soft_wrap=True, markup=False, highlight=False,
                               emoji=False)
        return True

    @classmethod
    def stop(cls) -> None:
        if cls.live is not None:
            live, cls.live = cls.live, None
            live.stop()
        cls.tasks = {}


def enable_bar(on: bool, stream=None) -> None:
    """Draw (or stop drawing) the live bar of the open tasks on `stream` (default the
    process's stderr); the command line turns it on for a terminal or --progress."""
    _Bar.stop()
    _Bar.wanted, _Bar.stream = bool(on), stream


def bar_wanted(flag: bool, verbosity: int, stream=None) -> bool:
    """Whether the command line draws the bar: never with --quiet (verbosity -1), always
    with --progress (`flag`), else only when stderr (`stream`) is a terminal."""
    if verbosity < 0:
        return False
    if flag:
        return True
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


class _StderrHandler(logging.StreamHandler):
    """A handler on whatever sys.stderr is when a record is emitted (so a test that
    captures stderr, or a second run in one process, gets its own lines)."""

    def emit(self, record):
        if _Bar.line(self.format(record)):  # above the live bar, on its console
            return
        self.stream = sys.stderr
        super().emit(record)


def configure_logging(verbosity: int = 0) -> None:
    """Print the library's log on stderr as plain lines: verbosity -1 (--quiet) shows
    warnings only, 0 progress too, 1 (--verbose) debug lines as well."""
    level = {-1: logging.WARNING, 0: logging.INFO}.get(verbosity, logging.DEBUG)
    for handler in list(log.handlers):
        if isinstance(handler, _StderrHandler):
            log.removeHandler(handler)
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter("%(message)s"))
    log.addHandler(handler)
    log.setLevel(level)
    log.propagate = False
