"""Progress display of a benchmark run (stderr): the design phase and the scoring phase.

On a terminal (``stream.isatty()``) each phase draws tqdm bars: one bar counting the
designs (fits) with the elapsed time kept ticking during a long fit and the designs
still waited for, then one bar per detector counting its episodes. Elsewhere (a log
file, CI, a pipe) carriage-return bars would pile up, so a plain status line is printed
every ``interval_s`` seconds instead, plus one closing line per phase.

Both phases are context managers::

    progress = RunProgress(enabled=True)
    with progress.design(["uio (rig 0)", "mmp (rig 0)"]) as phase:
        ...
        phase.done("mmp (rig 0)")
    with progress.scoring({"uio": 40, "mmp": 40}) as phase:
        ...
        phase.done("uio", error=False)
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Mapping, Sequence

__all__ = ["RunProgress", "DEFAULT_INTERVAL_S"]

#: Seconds between two plain status lines when the stream is not a terminal.
DEFAULT_INTERVAL_S = 10.0

#: Seconds between two redraws of a terminal bar while nothing finishes.
_TTY_TICK_S = 1.0


class _Phase:
    """Counters of one phase, a ticker thread and the bars or plain lines."""

    def __init__(self, owner: RunProgress, name: str, totals: Mapping[str, int],
                 per_item_bars: bool, unit: str):
        self.owner, self.name, self.unit = owner, name, unit
        self.totals = dict(totals)
        self.counts = {k: 0 for k in self.totals}
        self.errors = 0
        self.t0 = time.perf_counter()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.bars = {}
        if owner.tty:
            from tqdm import tqdm

            if per_item_bars:
                width = max((len(k) for k in self.totals), default=0)
                for i, (k, n) in enumerate(self.totals.items()):
                    self.bars[k] = tqdm(total=n, desc=k.ljust(width), unit=unit, position=i,
                                        file=owner.stream, dynamic_ncols=True, leave=True)
            else:
                self.bars[None] = tqdm(total=sum(self.totals.values()), desc=name, unit=unit,
                                       file=owner.stream, dynamic_ncols=True, leave=True)
        tick = _TTY_TICK_S if owner.tty else owner.interval_s
        self._thread = threading.Thread(target=self._tick, args=(tick,), daemon=True)
        self._thread.start()

    def done(self, item: str, error: bool = False) -> None:
        """One unit of ``item`` finished (``error``: with an error row)."""
        with self._lock:
            self.counts[item] = self.counts.get(item, 0) + 1
            self.errors += bool(error)
        bar = self.bars.get(item, self.bars.get(None))
        if bar is not None:
            bar.update(1)
            if error:
                bar.set_postfix(errors=self.errors, refresh=False)
            self._postfix(bar)

    def _postfix(self, bar) -> None:
        if None in self.bars and self.name == "design":
            waiting = self.waiting()
            bar.set_postfix_str(f"waiting for {', '.join(waiting[:3])}"
                                + (" ..." if len(waiting) > 3 else "") if waiting else "",
                                refresh=False)

    def waiting(self) -> list[str]:
        """Items with units not yet finished."""
        with self._lock:
            return [k for k, n in self.totals.items() if self.counts.get(k, 0) < n]

    def status_line(self) -> str:
        """One plain line: done/total, elapsed time, per-item counts or what is waited for."""
        with self._lock:
            done, total = sum(self.counts.values()), sum(self.totals.values())
            per = [f"{k} {self.counts.get(k, 0)}/{n}" for k, n in self.totals.items()]
        t = time.perf_counter() - self.t0
        line = f"{self.name}: {done}/{total} {self.unit}s done, {t:.0f} s"
        if self.name == "design":
            waiting = self.waiting()
            more = f" (+{len(waiting) - 4} more)" if len(waiting) > 4 else ""
            return line + (f"; waiting for {', '.join(waiting[:4])}{more}" if waiting else "")
        return line + f", {self.errors} error(s): " + ", ".join(per)

    def _tick(self, every_s: float) -> None:
        while not self._stop.wait(every_s):
            if self.owner.tty:
                for bar in self.bars.values():
                    self._postfix(bar)
                    bar.refresh()
            else:
                self.owner.write(self.status_line())

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        for bar in self.bars.values():
            bar.close()
        if not self.owner.tty:
            self.owner.write(self.status_line() + " (finished)")

    def __enter__(self) -> _Phase:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _NoPhase:
    """A disabled phase: counts nothing, prints nothing."""

    def done(self, item: str, error: bool = False) -> None:
        pass

    def __enter__(self) -> _NoPhase:
        return self

    def __exit__(self, *exc) -> None:
        pass


class RunProgress:
    """Progress of a run on ``stream`` (default stderr); nothing when not ``enabled``.

    Parameters
    ----------
    enabled : bool
    stream : text stream, optional
    interval_s : float
        Seconds between plain status lines when ``stream`` is not a terminal.
    tty : bool, optional
        Draw bars (default: ``stream.isatty()``).
    """

    def __init__(self, enabled: bool = True, stream=None, interval_s: float = DEFAULT_INTERVAL_S,
                 tty: bool | None = None):
        self.enabled = bool(enabled)
        self.stream = stream if stream is not None else sys.stderr
        if not interval_s > 0:
            raise ValueError(f"interval_s must be > 0 s, got {interval_s!r}")
        self.interval_s = float(interval_s)
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty()) if tty is None and callable(isatty) else bool(tty)

    def write(self, line: str) -> None:
        """A line on the stream, above any bar."""
        if self.tty:
            from tqdm import tqdm

            tqdm.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)

    def design(self, items: Sequence[str]):
        """Phase of the fits ``items`` (one unit each)."""
        if not self.enabled or not items:
            return _NoPhase()
        return _Phase(self, "design", {k: 1 for k in items}, per_item_bars=False,
                      unit="design")

    def scoring(self, totals: Mapping[str, int]):
        """Phase of the scoring: ``{detector label: episodes to score}``."""
        totals = {k: int(n) for k, n in totals.items() if n > 0}
        if not self.enabled or not totals:
            return _NoPhase()
        return _Phase(self, "scoring", totals, per_item_bars=True, unit="episode")
