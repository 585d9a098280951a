"""The scenarios that ship with the package: the repository's scenarios/, as package data.

``hil/shipped`` is a link to ``scenarios/`` in the source tree (an editable install reads
the repository's files) and a copy of its TOML files in a wheel, so that ``hil sim
paper_case_a`` works from an installed package as well as from a checkout; a path still
works everywhere and wins over a name.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path


def shipped_dir() -> Path | None:
    """Where the shipped scenarios are, or None (a package built without them)."""
    d = Path(str(resources.files("hil") / "shipped"))
    return d if d.is_dir() else None


def names() -> list[str]:
    """The shipped scenarios' names (file stems), sorted."""
    d = shipped_dir()
    return sorted(p.stem for p in d.glob("*.toml")) if d else []


def find(name: str) -> Path | None:
    """The shipped scenario called ``name`` (``paper_case_a`` or ``paper_case_a.toml``)."""
    d = shipped_dir()
    if d is None or "/" in name or "\\" in name:
        return None
    p = d / (name if name.endswith(".toml") else f"{name}.toml")
    return p if p.is_file() else None


def summary(path: Path) -> str:
    """The first paragraph of a scenario's ``description``, on one line (its name when it
    has none)."""
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return "(unreadable)"
    text = str(doc.get("description") or doc.get("name") or path.stem).strip()
    return " ".join(text.split("\n\n")[0].split()) or path.stem
