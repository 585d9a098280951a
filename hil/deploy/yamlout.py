"""A block-style YAML writer for plain data (dict, list, str, int, float, bool, None).

Why not PyYAML: none of hil's dependencies needs it, and a compose file is plain data.
Sequences of scalars are written in flow style, like JSON arrays. Every string is
written as a JSON string, which is also a YAML double-quoted scalar with
the same escapes, so no value can be misread ("no", "1.0", "7447:7447", "${VAR}" stay
strings). Mapping keys are written bare when they are simple names, quoted otherwise.
The output is deterministic: mapping keys keep their insertion order.

Shared blocks: a value wrapped in ``Anchor(name, value)`` is written with the anchor
``&name``, ``Alias(name)`` is written as ``*name``, and the key ``<<`` (YAML's merge key,
which compose files use with ``x-`` extension fields) is written bare: quoted, it would be
an ordinary key. ``expand`` gives back the plain data a YAML reader makes of them.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

_BARE_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*")
_RESERVED = {"y", "n", "yes", "no", "on", "off", "true", "false", "null"}
INDENT = "  "
MERGE = "<<"


@dataclass(frozen=True)
class Anchor:
    """``value``, written once with the anchor ``&name`` so that aliases can repeat it."""

    name: str
    value: object


@dataclass(frozen=True)
class Alias:
    """The value anchored as ``name`` (``*name``)."""

    name: str


def expand(data: object, anchors: dict[str, object] | None = None) -> object:
    """``data`` with anchors unwrapped, aliases replaced and ``<<`` merged, as a YAML
    reader gives it (keys written beside a merge override the merged ones)."""
    anchors = {} if anchors is None else anchors
    if isinstance(data, Anchor):
        anchors[data.name] = expand(data.value, anchors)
        return anchors[data.name]
    if isinstance(data, Alias):
        return anchors[data.name]
    if isinstance(data, list | tuple):
        return [expand(v, anchors) for v in data]
    if not isinstance(data, dict):
        return data
    out: dict = {}
    own = {k: expand(v, anchors) for k, v in data.items()}
    merged = own.pop(MERGE, None)
    for m in (merged if isinstance(merged, list) else [merged] if merged else []):
        out.update(m)
    out.update(own)
    return out


def scalar(value: object) -> str:
    """One scalar as YAML text (strings JSON-quoted, so they always stay strings)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write the non-finite number {value!r}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    raise TypeError(f"cannot write a {type(value).__name__} as YAML")


def key(name: object) -> str:
    """A mapping key: bare when it is a simple name, quoted otherwise."""
    if not isinstance(name, str):
        raise TypeError(f"mapping keys must be strings, got {name!r}")
    if name == MERGE or (_BARE_KEY.fullmatch(name) and name.lower() not in _RESERVED):
        return name
    return json.dumps(name, ensure_ascii=False)


def _lines(value: object, depth: int) -> list[str]:
    """The lines of a mapping or sequence at indentation ``depth``."""
    pad = INDENT * depth
    out: list[str] = []
    if isinstance(value, dict):
        for k, v in value.items():
            tag, v = (f" &{v.name}", v.value) if isinstance(v, Anchor) else ("", v)
            if _is_block(v):
                out += [f"{pad}{key(k)}:{tag}", *_lines(v, depth + 1)]
            else:
                out.append(f"{pad}{key(k)}:{tag} {_inline(v)}")
        return out
    for item in value:  # a non-empty list
        if _is_block(item):
            first, *rest = _lines(item, depth + 1)
            out += [f"{pad}- {first.lstrip()}", *rest]
        else:
            out.append(f"{pad}- {_inline(item)}")
    return out


def _is_block(value: object) -> bool:
    """Non-empty mappings, and sequences holding a mapping or a sequence, take lines of
    their own; a sequence of scalars is written inline (``["python", "-m", ...]``)."""
    if isinstance(value, dict):
        return len(value) > 0
    if isinstance(value, list | tuple):
        return any(isinstance(v, dict | list | tuple) for v in value)
    return False


def _inline(value: object) -> str:
    if isinstance(value, Alias):
        return f"*{value.name}"
    if isinstance(value, dict):
        return "{}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(scalar(v) for v in value) + "]"
    return scalar(value)


def dump(data: dict, header: str = "") -> str:
    """``data`` as a YAML document, after ``header`` written as ``#`` comment lines."""
    comments = [f"# {line}".rstrip() for line in header.splitlines()]
    return "\n".join([*comments, *_lines(data, 0)]) + "\n"
