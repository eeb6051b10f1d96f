"""Arrangement problems made from the block font: words (real scale) and characters (paper units).

:func:`make_word_problem` lays out a text as block-aligned letters on a diagonal
baseline, like the paper's real-world Word-IcRa problem (section VI-C): one class
and one linear-assignment goal per letter, a colour per letter. Lengths are in mm.

:func:`make_character_problem` is the paper's simulated Character problem
(section VI-A): one letter of identical 4 x 4 blocks, in paper units.

Both return the problem as plain data (the YAML mapping); :func:`write_problem`
validates such a mapping with :func:`~rearrange_drake.core.problem_file.parse_problem` and
writes it atomically.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import yaml

from . import font
from .colors import color_value
from .errors import ProblemError
from .files import write_text_atomic
from .initial_states import MAX_RANDOM_PACKING
from .problem_file import parse_problem

DEFAULT_PALETTE = ("blue", "yellow", "red", "green", "orange", "purple", "pink", "cyan", "brown", "grey")
"""Letter colours, cycled; the first four are Word-IcRa's (blue I, yellow c, red R, green a)."""


# Real-world set-up of the paper (section VI-C/D), in mm.
REAL_PUSHER = {"shape": "fence", "length": 19.05, "thickness": 6.0}
WORD_PLANNER = {"velocity_set": "nesw", "greedy_distance": 100.0, "random_distance": 25.0,
                "greedy_probability": 0.9999, "rho0": 1.7, "time_limit_s": 120.0,
                # not the paper's: after 2000 policy steps without progress, kick, alternately by
                # pushing a stuck block out of its letter and by a more random local search
                # (the suite's words, 13/30 -> 24/30 at 120 s; benchmarks/generality.md)
                "kick_after_steps": 2000, "kick_move": "mixed",
                # not the paper's: distances to a letter's slots go around the other letters, so
                # greedy pushes do not carry blocks into them (benchmarks/generality.md)
                "detours": True}



def word_time_limit_s(num_blocks: int) -> float:
    """The planning time limit written for a word of ``num_blocks`` blocks: Word-IcRa's 120 s
    per started 64 blocks, at most 600 s (the generality suite's limits for 200+ blocks)."""
    return float(min(600, 120 * max(1, -(-int(num_blocks) // 64))))


# Simulated set-up of the paper (section VI-A/B), in paper units (1 unit = 6.35 mm).
PAPER_UNITS = {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"}
CHARACTER_PLANNER = {"velocity_set": "nesw", "greedy_distance": 20.0, "random_distance": 4.0,
                     "greedy_probability": 0.999, "rho0": 1.7, "time_limit_s": 20.0}


def _r(v: float) -> float:
    """Round a length for the file (3 decimals, no -0.0)."""
    return round(float(v), 3) + 0.0


def _font_summary() -> str:
    chars = sorted(c for c in font.FONT if c != " ")
    return "".join(chars) + " and space"


def make_word_problem(text: str, *, colors: list[str] | None = None,
                      workspace_mm: tuple[float, float] = (420.0, 310.0), out_of_bounds_mm: float = 20.0,
                      block_mm: float = 25.4, name: str | None = None,
                      diagonal_step_mm: float | None = None, letter_gap_mm: float | None = None,
                      margin_mm: float | None = None, tolerance_mm: float = 3.0,
                      weights: tuple[float, float, float] = (1.0, 1.0, 31.75),
                      presorted: bool = True, description: str | None = None) -> dict[str, Any]:
    """The problem "arrange ``text`` in blocks" as plain data, in mm (real-world scale).

    Each character is a 3 x 5 font glyph with blocks on a pitch of ``block_mm``; glyph
    boxes are ``letter_gap_mm`` apart (default half a block) and each is shifted by
    ``diagonal_step_mm`` in y from the previous one (default one block down: a diagonal
    baseline); the word is centred in the workspace. Spaces take a glyph's place and
    hold no blocks. Letter k (spaces not counted) is class ``L{k}-{char}`` with colour
    ``colors[k]`` (cycled; default :data:`DEFAULT_PALETTE`) and one assignment goal
    (``weights`` over mm, mm, rad; ``tolerance_mm``). With ``presorted`` each class
    starts at random in its own cell of a grid over the inner region, else all start
    at random anywhere in it.

    Raises ProblemError if a character is not in the font, the word does not fit the
    inner region with ``margin_mm`` (default half a block) to spare, or the blocks are
    too many to place at random.
    """
    source = f"word {text!r}"
    if not isinstance(text, str) or not text.strip():
        raise ProblemError(source, "text", "no letters to arrange")
    for i, ch in enumerate(text):
        if ch not in font.FONT:
            raise ProblemError(source, f"text[{i}]", f"character {ch!r} is not in the font (it has {_font_summary()})")
    step_y = -block_mm if diagonal_step_mm is None else float(diagonal_step_mm)
    gap = 0.5 * block_mm if letter_gap_mm is None else float(letter_gap_mm)
    margin = 0.5 * block_mm if margin_mm is None else float(margin_mm)
    if block_mm <= 0 or gap < 0 or margin < 0:
        raise ProblemError(source, "block_mm", "block size must be > 0 and gap, margin >= 0")
    if _r(block_mm) <= 0:
        raise ProblemError(source, "block_mm", f"block size {block_mm:g} mm is below the file's resolution "
                                               f"of 0.001 mm")
    palette = list(colors) if colors is not None else list(DEFAULT_PALETTE)
    if not palette:
        raise ProblemError(source, "colors", "must name at least one colour")

    width, height = (float(v) for v in workspace_mm)
    band = float(out_of_bounds_mm)
    inner = (-width / 2 + band, width / 2 - band, -height / 2 + band, height / 2 - band)
    if inner[0] >= inner[1] or inner[2] >= inner[3]:
        raise ProblemError(source, "out_of_bounds_mm", f"band {band:g} mm leaves no inner region in a "
                                                       f"{width:g} x {height:g} mm workspace (--workspace WxH)")

    # glyph box centres: left to right, each step_y lower (or higher) than the last, centred
    n = len(text)
    advance = font.GLYPH_WIDTH * block_mm + gap
    letters = []  # (class name, colour, [(x, y), ...])
    labels = []  # e.g. "9 blue 'I'", for the description
    for k, ch in enumerate(text):
        cx = (k - (n - 1) / 2) * advance
        cy = (k - (n - 1) / 2) * step_y
        if ch == " ":
            continue
        points = [(cx + ox * block_mm, cy + oy * block_mm) for ox, oy in font.glyph_offsets(ch)]
        li = len(letters)
        label = palette[li % len(palette)]
        color = color_value(label, source, f"colors[{li % len(palette)}]")
        letters.append((f"L{li}-{ch}", color, points))
        labels.append(f"{len(points)} {label} {ch!r}")

    xs = [p[0] for _, _, pts in letters for p in pts]
    ys = [p[1] for _, _, pts in letters for p in pts]
    ext = (min(xs) - block_mm / 2, max(xs) + block_mm / 2, min(ys) - block_mm / 2, max(ys) + block_mm / 2)
    if (ext[0] < inner[0] + margin or ext[1] > inner[1] - margin
            or ext[2] < inner[2] + margin or ext[3] > inner[3] - margin):
        raise ProblemError(source, "text",
                           f"the word is {ext[1] - ext[0]:.4g} x {ext[3] - ext[2]:.4g} mm; it does not fit the "
                           f"{inner[1] - inner[0]:g} x {inner[3] - inner[2]:g} mm inner region of the "
                           f"{width:g} x {height:g} mm workspace with a {margin:g} mm margin (give a larger "
                           f"workspace: --workspace WxH, or a smaller --block-size)")

    # initial regions: a near-square grid of cells over the inner region, one per letter
    area = block_mm * block_mm
    total = sum(len(pts) for _, _, pts in letters)
    inner_area = (inner[1] - inner[0]) * (inner[3] - inner[2])
    if total * area / inner_area > MAX_RANDOM_PACKING:
        raise ProblemError(source, "text", f"{total} blocks fill {total * area / inner_area:.2f} of the inner "
                                           f"region; at most {MAX_RANDOM_PACKING} can be placed at random "
                                           f"(give a larger workspace: --workspace WxH)")
    initial: dict[str, Any] = {"random": {}}
    if presorted:
        rows = max(1, round(math.sqrt(len(letters) * (inner[3] - inner[2]) / (inner[1] - inner[0]))))
        cols = math.ceil(len(letters) / rows)
        cw, ch_ = (inner[1] - inner[0]) / cols, (inner[3] - inner[2]) / rows
        regions = {}
        for li, (cname, _, pts) in enumerate(letters):
            r, c = divmod(li, cols)
            region = [_r(inner[0] + c * cw), _r(inner[0] + (c + 1) * cw),
                      _r(inner[3] - (r + 1) * ch_), _r(inner[3] - r * ch_)]
            pf = len(pts) * area / (cw * ch_)
            if pf > MAX_RANDOM_PACKING:
                raise ProblemError(source, f"text[{cname}]",
                                   f"{len(pts)} blocks fill {pf:.2f} of their {cw:.4g} x {ch_:.4g} mm start "
                                   f"region; at most {MAX_RANDOM_PACKING} can be placed at random "
                                   f"(use presorted=False or fewer letters)")
            regions[cname] = region
        initial = {"random": {"class_regions": regions}}

    counts = ", ".join(labels)
    data: dict[str, Any] = {
        "name": name or "word-" + "-".join(text.lower().split()),
        "description": description or (f"Arrange {total} blocks into the word {text!r} ({counts}), "
                                       f"block-aligned on a diagonal baseline; real-world scale in mm"),
        "units": {"length": "mm", "angle": "deg"},
        "workspace": {"size": [_r(width), _r(height)], "out_of_bounds": _r(band)},
        "pusher": dict(REAL_PUSHER),
        "blocks": {"size": [_r(block_mm), _r(block_mm)],
                   "classes": [{"name": cname, "color": color, "count": len(pts)}
                               for cname, color, pts in letters]},
        "initial": initial,
        "goals": [{"blocks": {"class": cname}, "type": "assignment",
                   "points": [[_r(x), _r(y), 0.0] for x, y in pts],
                   "weights": [float(w) for w in weights], "tolerance": float(tolerance_mm)}
                  for cname, _, pts in letters],
        "planner": dict(WORD_PLANNER, time_limit_s=word_time_limit_s(total)),
    }
    parse_problem(data, source=source, default_name=data["name"])
    return data


def make_character_problem(char: str, *, name: str | None = None) -> dict[str, Any]:
    """The paper's Character problem for one glyph, as plain data in paper units.

    Identical 4 x 4 blocks in a 40 x 40 workspace (band 2), the glyph centred at the
    origin on a pitch of 4 units, one assignment goal (weights [1, 1, 5], tolerance 0.1,
    goal theta 0), random initial state, section VI-B planner parameters.
    """
    source = f"character {char!r}"
    if len(char) != 1 or char not in font.FONT or char == " ":
        raise ProblemError(source, "char", f"not a font character (the font has {_font_summary()})")
    pitch = 4.0
    points = [[_r(ox * pitch), _r(oy * pitch), 0.0] for ox, oy in font.glyph_offsets(char)]
    label = char if char.isupper() or char.isdigit() else f"lowercase {char}"
    data: dict[str, Any] = {
        "name": name or f"character-{char}",
        "description": f"Arrange {len(points)} identical blocks into the letter {label} "
                       f"(paper VI-A Character; pf {len(points) * 16 / 36 ** 2:.2f})",
        "units": dict(PAPER_UNITS),
        "workspace": {"size": [40.0, 40.0], "out_of_bounds": 2.0},
        "pusher": {"shape": "fence", "length": 3.0, "thickness": 0.5},
        "blocks": {"size": [4.0, 4.0], "classes": [{"name": "grey", "count": len(points)}]},
        "initial": {"random": {}},
        "goals": [{"blocks": "all", "type": "assignment", "points": points,
                   "weights": [1.0, 1.0, 5.0], "tolerance": 0.1}],
        "planner": dict(CHARACTER_PLANNER),
    }
    parse_problem(data, source=source, default_name=data["name"])
    return data


# --------------------------------------------------------------------------- writing
class _Dumper(yaml.SafeDumper):
    """Block-style mappings; lists of numbers (poses, sizes, regions) on one line."""


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    flow = bool(data) and all(isinstance(v, (int, float, str)) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)


def dump_problem(data: dict[str, Any], header: str | None = None) -> str:
    """The YAML text of a problem mapping, with ``header`` as leading ``#`` comment lines."""
    text = yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=100,
                     allow_unicode=True)
    if header:
        lines = "".join(f"# {line}".rstrip() + "\n" for line in header.strip("\n").splitlines())
        text = lines + text
    return text


def sync_problem_files(files: dict[str, tuple[dict[str, Any], str | None]], folder: str | os.PathLike, *,
                       check: bool) -> list[str]:
    """Write each ``file name -> (data, header)`` into ``folder`` whose text differs from the
    file there (``check``: write nothing). Returns the names that were (or, with ``check``,
    would be) written."""
    changed = []
    for fname, (data, header) in files.items():
        path = Path(folder) / fname
        text = dump_problem(data, header)
        if path.is_file() and path.read_text(encoding="utf-8") == text:
            continue
        changed.append(fname)
        if not check:
            write_problem(data, path, header)
    return changed


def write_problem(data: dict[str, Any], path: str | os.PathLike, header: str | None = None) -> Path:
    """Validate ``data`` with parse_problem and write it as YAML to ``path`` atomically
    (:func:`~rearrange_drake.core.files.write_bytes_atomic`: readers never see a half-written
    file). Returns the path."""
    path = Path(path)
    parse_problem(data, source=str(path), default_name=path.stem)
    return write_text_atomic(dump_problem(data, header), path)
