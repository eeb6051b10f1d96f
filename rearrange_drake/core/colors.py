"""Block colours: the named palette, the default colour of a class, and ``#rrggbb`` parsing.

Problem files give a block's colour as ``#rrggbb``; the word generator also takes the palette
names below. The robot layer turns the hex string into an RGB triple with :func:`hex_to_rgb`.
"""

from __future__ import annotations

from .errors import ProblemError
from .yaml_nodes import excerpt

NAMED_COLORS = {"red": "#d62728", "blue": "#1f77b4", "green": "#2ca02c", "yellow": "#e8c81a",
                "orange": "#ff7f0e", "purple": "#9467bd", "grey": "#7f7f7f", "gray": "#7f7f7f",
                "black": "#222222", "pink": "#e377c2", "cyan": "#17becf", "brown": "#8c564b"}
"""Palette name -> ``#rrggbb`` (matplotlib's tab10 shades, a darker yellow)."""

DEFAULT_COLOR = "#7f7f7f"
"""Grey: the colour of a class whose name is not a palette name."""

_HEX_DIGITS = frozenset("0123456789abcdefABCDEF")


def default_color(class_name: str) -> str:
    """The colour of a block class that gives none: its palette colour if the class is
    named after one (``red`` -> ``#d62728``), else grey."""
    return NAMED_COLORS.get(class_name.lower(), DEFAULT_COLOR)


def is_hex_color(text: object) -> bool:
    """True for a ``#rrggbb`` string."""
    return (isinstance(text, str) and len(text) == 7 and text.startswith("#")
            and all(c in _HEX_DIGITS for c in text[1:]))


def color_value(name: str, source: str, key: str) -> str:
    """A palette name as its ``#rrggbb`` colour; a ``#rrggbb`` string as is.

    Raises ProblemError (``source``, ``key``) for anything else.
    """
    if isinstance(name, str) and name.lower() in NAMED_COLORS:
        return NAMED_COLORS[name.lower()]
    if is_hex_color(name):
        return name
    raise ProblemError(source, key, f"unknown colour {excerpt(name)} (use '#rrggbb' or one of "
                                    f"{', '.join(sorted(NAMED_COLORS))})")


def hex_to_rgb(color: str) -> tuple[float, float, float]:
    """``#rrggbb`` (or ``rrggbb``) as an RGB triple in 0..1; ValueError otherwise."""
    c = color.lstrip("#")
    if len(c) != 6:
        raise ValueError(f"colour must be #rrggbb, got {excerpt(color)}")
    return tuple(int(c[i:i + 2], 16) / 255.0 for i in (0, 2, 4))  # type: ignore[return-value]
