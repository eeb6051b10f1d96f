"""A block font: each glyph is a small grid of cells, one block per ``#``.

Glyphs are at most 3 cells wide and exactly 5 cells tall (row 0 is the top), on a
pitch of one block ("block aligned", paper section VI-A/VI-C). Uppercase letters
and digits use the full 3 x 5 grid and have 6 to 13 blocks; lowercase letters use
the bottom 4 rows (row 0 is ascender space and stays empty).

The word-scale glyphs follow the paper's Word-IcRa block counts (section VI-C):
``I`` 9, ``c`` 6, ``R`` 10, ``a`` 7.

:func:`glyph_cells` turns a glyph into (column, row) cells; :func:`glyph_offsets`
into block-centre offsets in units of the pitch, centred on the glyph's 3 x 5 box.
"""

from __future__ import annotations

GLYPH_HEIGHT = 5
"""Rows in every glyph."""

GLYPH_WIDTH = 3
"""Columns in every glyph."""

# Each glyph: GLYPH_HEIGHT strings of GLYPH_WIDTH characters, top row first.
FONT: dict[str, tuple[str, ...]] = {
    "A": (".#.", "#.#", "###", "#.#", "#.#"),
    "B": ("##.", "#.#", "##.", "#.#", "##."),
    "C": (".##", "#..", "#..", "#..", ".##"),
    "D": ("##.", "#.#", "#.#", "#.#", "##."),
    "E": ("###", "#..", "###", "#..", "###"),
    "F": ("###", "#..", "###", "#..", "#.."),
    "G": (".##", "#..", "#.#", "#.#", ".##"),
    "H": ("#.#", "#.#", "###", "#.#", "#.#"),
    "I": ("###", ".#.", ".#.", ".#.", "###"),
    "J": ("..#", "..#", "..#", "#.#", ".#."),
    "K": ("#.#", "##.", "#..", "##.", "#.#"),
    "L": ("#..", "#..", "#..", "#..", "###"),
    "M": ("#.#", "###", "###", "#.#", "#.#"),
    "N": ("#.#", "###", "###", "###", "#.#"),
    "O": (".#.", "#.#", "#.#", "#.#", ".#."),
    "P": ("##.", "#.#", "##.", "#..", "#.."),
    "Q": (".#.", "#.#", "#.#", "##.", ".##"),
    "R": ("##.", "#.#", "##.", "#.#", "#.#"),
    "S": (".##", "#..", ".#.", "..#", "##."),
    "T": ("###", ".#.", ".#.", ".#.", ".#."),
    "U": ("#.#", "#.#", "#.#", "#.#", "###"),
    "V": ("#.#", "#.#", "#.#", "#.#", ".#."),
    "W": ("#.#", "#.#", "###", "###", "#.#"),
    "X": ("#.#", "#.#", ".#.", "#.#", "#.#"),
    "Y": ("#.#", "#.#", ".#.", ".#.", ".#."),
    "Z": ("###", "..#", ".#.", "#..", "###"),
    # lowercase (x-height 4 rows)
    "a": ("...", ".#.", "#.#", "#.#", ".##"),
    "c": ("...", ".##", "#..", "#..", ".##"),
    # digits
    "0": ("###", "#.#", "#.#", "#.#", "###"),
    "1": (".#.", "##.", ".#.", ".#.", "###"),
    "2": ("##.", "..#", ".#.", "#..", "###"),
    "3": ("##.", "..#", ".#.", "..#", "##."),
    "4": ("#.#", "#.#", "###", "..#", "..#"),
    "5": ("###", "#..", "##.", "..#", "##."),
    "6": (".##", "#..", "###", "#.#", "###"),
    "7": ("###", "..#", ".#.", ".#.", ".#."),
    "8": ("###", "#.#", "###", "#.#", "###"),
    "9": ("###", "#.#", "###", "..#", "##."),
    # a space: no blocks, one glyph wide
    " ": ("...", "...", "...", "...", "..."),
}


def glyph(char: str) -> tuple[str, ...]:
    """The rows of ``char``'s glyph; KeyError if the font has no such character."""
    return FONT[char]


def glyph_cells(char: str) -> list[tuple[int, int]]:
    """Filled cells of ``char`` as (column, row), row 0 at the top, in reading order."""
    return [(c, r) for r, row in enumerate(FONT[char]) for c, ch in enumerate(row) if ch == "#"]


def glyph_offsets(char: str) -> list[tuple[float, float]]:
    """Block centres of ``char`` in pitch units, relative to the centre of its 3 x 5 box (y up)."""
    cx = (GLYPH_WIDTH - 1) / 2
    cy = (GLYPH_HEIGHT - 1) / 2
    return [(c - cx, cy - r) for c, r in glyph_cells(char)]


def block_count(char: str) -> int:
    """Number of blocks in ``char``'s glyph."""
    return len(glyph_cells(char))


def _check_font() -> None:
    for ch, rows in FONT.items():
        if len(rows) != GLYPH_HEIGHT or any(len(r) != GLYPH_WIDTH or set(r) - {"#", "."} for r in rows):
            raise ValueError(f"font glyph {ch!r} is not {GLYPH_WIDTH} x {GLYPH_HEIGHT} of '#' and '.'")


_check_font()
