"""The live view of a run: time, and per agent its mode, alarm, detections and plant timing.

It reads the nodes' health documents (about 1 Hz each), which carry the controller's latest
status (mode, alarm, armed, alarm count, verifier counters) and the plant's tick lateness.
Subscribing the supervisor to every status message instead would cost it 5000 messages a
second at 1 kHz for a display refreshed four times a second. On a terminal it is a rich
Live table; otherwise one line every few seconds (logs, CI). Faults (a node died, froze,
was restarted) are said at once as their own line (``say``), and the restarts so far are
part of every view.
"""

from __future__ import annotations

import time
from types import TracebackType

from rich.console import Console
from rich.live import Live
from rich.table import Table

LINE_PERIOD_S = 5.0


def _get(doc: dict | None, *path: str) -> object:
    for p in path:
        if not isinstance(doc, dict):
            return None
        doc = doc.get(p)
    return doc


class Progress:
    def __init__(self, console: Console, run_id: str, n: int, duration: float) -> None:
        self.console = console
        self.run_id, self.n, self.duration = run_id, n, duration
        self.t = 0.0
        self.health: dict[str, dict] = {}
        self.restarts: dict[str, int] = {}
        self._live: Live | None = None
        self._last_line = 0.0

    def __enter__(self) -> Progress:
        if self.console.is_terminal:
            self._live = Live(self.render(), console=self.console, refresh_per_second=4)
            self._live.__enter__()
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._live is not None:
            self._live.update(self.render())
            self._live.__exit__(et, e, tb)

    def update(self, t: float, health: dict[str, dict],
               restarts: dict[str, int] | None = None) -> None:
        self.t, self.health = t, health
        self.restarts = dict(restarts or {})
        if self._live is not None:
            self._live.update(self.render())
        elif time.monotonic() - self._last_line >= LINE_PERIOD_S:
            self._last_line = time.monotonic()
            self.console.print(self.line())

    def say(self, text: str) -> None:
        """A fault line, printed now (rich prints it above a live table)."""
        self.console.print(text, highlight=False, markup=False)

    def _restart_text(self) -> str:
        return ("restarts: " + ", ".join(f"{k} x{v}" for k, v in sorted(self.restarts.items()))
                if self.restarts else "")

    def _agent(self, i: int) -> tuple[str, ...]:
        c, p = self.health.get(f"controller-{i}"), self.health.get(f"plant-{i}")
        mode = {0: "normal", 1: "[bold red]DEFENSE[/]"}.get(_get(c, "mode"), "-")  # type: ignore[arg-type]
        alarm = _get(c, "alarm")
        rej = _get(c, "rejected")
        p99 = _get(p, "lateness", "p99_us")
        return (str(i), mode, "[red]yes[/]" if alarm else ("no" if alarm is not None else "-"),
                "yes" if _get(c, "armed") else "no", str(_get(c, "alarms") or 0),
                str(_get(c, "accepted") or 0),
                str(sum(rej.values()) if isinstance(rej, dict) else 0),
                f"{p99:.0f}" if isinstance(p99, float) else "-",
                str(_get(p, "deadline_misses") or 0))

    def render(self) -> Table:
        t = Table(title=f"run {self.run_id}: t = {max(self.t, 0.0):.1f} / {self.duration:g} s",
                  header_style="bold", caption=self._restart_text() or None)
        for col in ("agent", "mode", "alarm", "armed", "detections", "meas ok", "rejected",
                    "plant p99 us", "misses"):
            t.add_column(col, justify="right")
        for i in range(1, self.n + 1):
            t.add_row(*self._agent(i))
        return t

    def line(self) -> str:
        parts = []
        for i in range(1, self.n + 1):
            c = self.health.get(f"controller-{i}")
            parts.append(f"{i}:{'D' if _get(c, 'mode') == 1 else 'n'}"
                         f"{'!' if _get(c, 'alarm') else ''}")
        extra = self._restart_text()
        return (f"t = {max(self.t, 0.0):5.1f} / {self.duration:g} s  " + " ".join(parts)
                + (f"  {extra}" if extra else ""))
