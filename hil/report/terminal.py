"""Terminal presentation shared by every command that prints tables of numbers."""

from __future__ import annotations

from rich import box
from rich.table import Table


def compact_table(title: str) -> Table:
    """A table of numbers for 80 columns: no side borders, one space between columns;
    headers of a few characters a line (split with newlines) keep every number whole."""
    return Table(title=title, header_style="bold", box=box.SIMPLE_HEAD, pad_edge=False,
                 padding=(0, 0))
