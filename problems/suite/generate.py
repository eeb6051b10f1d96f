#!/usr/bin/env python3
"""Generate the generality suite: problems beyond the paper's five (idempotent).

Writes one problem file per entry of :func:`suite` into this folder: singulation with several
targets and denser than the paper's, separation into grids up to 8 x 8, repositioning a few
blocks among many free ones, letters and words with holes (mixed case and digits), sorting into
2 to 8 classes with uneven counts and goal regions of different sizes, mixed block sizes, and
100 to 300 blocks. Each file sets the time limit a user would accept (at most 120 s; 600 s for
200 blocks or more). Run from anywhere:

    python problems/suite/generate.py            # write the files
    python problems/suite/generate.py --check    # exit 1 if any file is missing or stale

Benchmark: ``rearrange bench --problems <the files, comma-separated> --trials 10`` (the commands are in
benchmarks/generality.md).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from rearrange_drake.core.words import (  # noqa: E402
    make_character_problem, make_word_problem, sync_problem_files,
)

UNITS = {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"}
FENCE = {"shape": "fence", "length": 3.0, "thickness": 0.5}
SQUARE = {"shape": "square", "size": 0.5}
COLOURS = ["red", "blue", "yellow", "green", "orange", "purple", "cyan", "magenta"]


def _base(name: str, description: str, *, size: float, pusher=FENCE, blocks: dict, goals: list,
          planner: dict, initial: dict | None = None, band: float = 2.0) -> dict[str, Any]:
    return {"name": name, "description": description, "units": dict(UNITS),
            "workspace": {"size": [size, size], "out_of_bounds": band}, "pusher": dict(pusher),
            "blocks": blocks, "initial": initial or {"random": {}}, "goals": goals, "planner": planner}


def _planner(time_limit_s: float, *, greedy_distance: float = 20, random_distance: float = 4,
             greedy_probability: float = 0.85, **extra) -> dict:
    return {"velocity_set": "nesw", "greedy_distance": greedy_distance, "random_distance": random_distance,
            "greedy_probability": greedy_probability, "rho0": 1.7, "time_limit_s": time_limit_s, **extra}


def _grey(count: int, size=(4.0, 4.0)) -> dict:
    return {"size": list(size), "classes": [{"name": "grey", "count": count}]}


def _classes(counts: list[int]) -> dict:
    return {"size": [4.0, 4.0], "classes": [{"name": COLOURS[k], "count": c} for k, c in enumerate(counts)]}


def _grid(nx: int, ny: int, pitch: float) -> list[list[float]]:
    return [[round((i - (nx - 1) / 2) * pitch, 4), round((j - (ny - 1) / 2) * pitch, 4), 0.0]
            for i in range(nx) for j in range(ny)]


def _ring(count: int, radius: float, phase: float = 0.0) -> list[tuple[float, float]]:
    return [(round(radius * math.cos(phase + 2 * math.pi * k / count), 4),
             round(radius * math.sin(phase + 2 * math.pi * k / count), 4)) for k in range(count)]


def _sort_goals(points: list[tuple[float, float]], tolerances: list[float]) -> list[dict]:
    return [{"blocks": {"class": COLOURS[k]}, "type": "euclidean", "points": [[x, y, 0.0]],
             "weights": [1.0, 1.0, 0.0], "tolerance": float(t)} for k, ((x, y), t) in enumerate(zip(points, tolerances))]


QUADRANTS = [[9.0, 9.0, 0.0], [-9.0, 9.0, 0.0], [-9.0, -9.0, 0.0], [9.0, -9.0, 0.0]]


def _rest_to_quadrants(tolerance: float = 9.0, corners=QUADRANTS) -> dict:
    return {"blocks": "rest", "type": "assignment", "points": [list(c) for c in corners], "capacity": "unlimited",
            "weights": [1.0, 1.0, 0.0], "tolerance": tolerance}


def singulate() -> dict[str, dict]:
    out = {}
    out["singulate-36-dense"] = _base(
        "singulate-36-dense", "Singulate the block nearest the centre from 35 others (pf 0.44, denser than the paper's 0.41)",
        size=40, blocks=_grey(36), initial={"random": {"region": "inner"}},
        goals=[{"blocks": {"nearest_to": [0, 0]}, "type": "euclidean", "points": [[0, 0, 0]],
                "weights": [1, 1, 0], "tolerance": 0.5}, _rest_to_quadrants()],
        planner=_planner(60, random_distance=8))
    corners = [[11.0, 11.0, 0.0], [-11.0, 11.0, 0.0], [-11.0, -11.0, 0.0], [11.0, -11.0, 0.0]]
    out["singulate-3-targets"] = _base(
        "singulate-3-targets", "Singulate three blocks on a line (nearest to (-12, 0), (0, 0), (12, 0)) from 27 others",
        size=40, blocks=_grey(30), initial={"random": {"region": "inner"}},
        goals=[{"blocks": {"nearest_to": [x, 0]}, "type": "euclidean", "points": [[x, 0, 0]],
                "weights": [1, 1, 0], "tolerance": 0.5} for x in (-12.0, 0.0, 12.0)]
        + [_rest_to_quadrants(6.0, corners)],
        # balanced regions: a block nearest to a corner region that already holds its share (7
        # of the 27) heads for another corner instead of waiting outside a full one
        # (benchmarks/generality.md: 10/10 against 6/10; singulate-2-corners, whose two regions
        # are nearly full at their share, lost with it, so only this file sets it)
        planner=_planner(90, random_distance=8, region_capacity="balanced"))
    out["singulate-2-corners"] = _base(
        "singulate-2-corners", "Singulate two blocks to opposite corners (pf 0.41); the rest into the other two quadrants",
        size=40, blocks=_grey(33), initial={"random": {"region": "inner"}},
        goals=[{"blocks": {"nearest_to": [12, 12]}, "type": "euclidean", "points": [[14, 14, 0]],
                "weights": [1, 1, 0], "tolerance": 0.5},
               {"blocks": {"nearest_to": [-12, -12]}, "type": "euclidean", "points": [[-14, -14, 0]],
                "weights": [1, 1, 0], "tolerance": 0.5},
               _rest_to_quadrants(10.0, [[-8.0, 8.0, 0.0], [8.0, -8.0, 0.0]])],
        # random kicks after 3000 steps without progress: a block waiting outside a region its
        # nearest blocks filled gets a branch whatever it costs (benchmarks/generality.md, "Kicks
        # for the walled-in blocks": 19/20 on seeds 0-19 against 16/20; seed 5 still stalls);
        # and a fresh start after 20,000 steps without progress, kicks included: seed 5's start
        # walls two blocks in where no push moves them ("Restarts": 20/20 at 175,000 steps)
        planner=_planner(90, random_distance=8, kick_after_steps=3000, kick_move="random",
                         restart_after_steps=20000))
    return out


def separate() -> dict[str, dict]:
    out = {}
    for n, size, pitch, limit in ((4, 40, 8.0, 60), (6, 52, 8.0, 120), (8, 64, 7.0, 120)):
        name = f"separate-{n}x{n}"
        out[name] = _base(
            name, f"Separate {n * n} blocks into a {n} x {n} grid of pitch {pitch:g} with a square pusher",
            size=size, pusher=SQUARE, blocks=_grey(n * n),
            goals=[{"blocks": "all", "type": "assignment", "points": _grid(n, n, pitch), "weights": [1, 1, 0],
                    "tolerance": 0.1}],
            planner=_planner(limit, greedy_probability=0.999))
    return out


def reposition() -> dict[str, dict]:
    out = {}
    pts = [[-10.0, 10.0, 0.0], [10.0, 0.0, 0.0], [-5.0, -12.0, 0.0]]
    out["reposition-3-of-30"] = _base(
        "reposition-3-of-30", "Move blocks 0, 1 and 2 to three points (tolerance 0.5) among 27 blocks with no goal",
        size=40, blocks=_grey(30),
        goals=[{"blocks": {"ids": [0, 1, 2]}, "type": "euclidean", "points": pts, "weights": [1, 1, 0],
                "tolerance": 0.5}],
        planner=_planner(60))
    pts5 = [[-14.0, 14.0, 0.0], [14.0, 14.0, 0.0], [0.0, 0.0, 0.0], [-14.0, -14.0, 0.0], [14.0, -14.0, 0.0]]
    out["reposition-5-of-40"] = _base(
        "reposition-5-of-40", "Move blocks 0-4 to the corners and the centre (tolerance 0.3) among 35 free blocks",
        size=48, blocks=_grey(40),
        goals=[{"blocks": {"ids": [0, 1, 2, 3, 4]}, "type": "euclidean", "points": pts5, "weights": [1, 1, 0],
                "tolerance": 0.3}],
        # clearing steps (benchmarks/generality.md): greedy pushes otherwise herd the free blocks
        # into walls around the goals; seeds 0-9 at 120,000 policy steps: 9/10 solved against 6/10;
        # with the words' mixed kicks as well, 10/10 at the 90 s limit ("Kicks for the walled-in blocks")
        planner=_planner(90, clear_probability=0.1, kick_after_steps=2000, kick_move="mixed"))
    out["reposition-1-aligned"] = _base(
        "reposition-1-aligned", "Move block 0 to the centre, aligned (yaw 0, weights [1, 1, 5], tolerance 0.2), "
                                "among 29 free blocks",
        size=40, blocks=_grey(30),
        goals=[{"blocks": {"ids": [0]}, "type": "euclidean", "points": [[0.0, 0.0, 0.0]], "weights": [1, 1, 5],
                "tolerance": 0.2}],
        planner=_planner(60))
    out["reposition-3-of-33-dense"] = _base(
        "reposition-3-of-33-dense", "Move blocks 0, 1 and 2 to the centre and two points near it (tolerance 0.5) "
                                    "among 30 free blocks (pf 0.41)",
        size=40, blocks=_grey(33), initial={"random": {"region": "inner"}},
        goals=[{"blocks": {"ids": [0, 1, 2]}, "type": "euclidean",
                "points": [[0.0, 0.0, 0.0], [-8.0, 6.0, 0.0], [8.0, -6.0, 0.0]], "weights": [1, 1, 0],
                "tolerance": 0.5}],
        # random kicks after 3000 steps without progress (benchmarks/generality.md, "Kicks for the
        # walled-in blocks"): seed 7's goal cell is held by a free block walled in by free blocks,
        # which no greedy or random push opens; 10/10 against 9/10 on seeds 0-9
        planner=_planner(60, kick_after_steps=3000, kick_move="random"))
    return out


def arrange() -> dict[str, dict]:
    out = {}
    for ch in ("B", "8", "Q"):
        data = make_character_problem(ch, name=f"character-hole-{ch}")
        data["planner"]["time_limit_s"] = 60
        out[data["name"]] = data
    words = {
        "word-ROBOT": ("ROBOT", (600.0, 380.0), "five capitals, four with holes (R, O, B, O), 43 blocks"),
        "word-aBc8": ("aBc8", (420.0, 330.0), "mixed case and a digit, holes in a, B and 8"),
        "word-2026": ("2026", (420.0, 330.0), "digits, holes in 0 and 6"),
    }
    for name, (text, ws, what) in words.items():
        data = make_word_problem(text, name=name.lower(), workspace_mm=ws,
                                 description=f"Arrange the word {text} ({what})")
        data.setdefault("planner", {})["time_limit_s"] = 120
        out[name.lower()] = data
    return out


def sort() -> dict[str, dict]:
    out = {}
    # goal regions sized so that a class fills at most about 0.4 of the disc its blocks may cover
    out["sort-2-uneven"] = _base(
        "sort-2-uneven", "Sort 16 red and 6 blue blocks: red to a large region on the left, blue to a small one on the right",
        size=48, blocks=_classes([16, 6]), goals=_sort_goals([(-8.0, 0.0), (14.0, 0.0)], [13.0, 7.0]),
        # the words' mixed kicks: seed 2's last blue block is buried two deep in the red cluster,
        # and only a kick takes it out (benchmarks/generality.md: 10/10 against 9/10 on seeds 0-9)
        planner=_planner(60, kick_after_steps=2000, kick_move="mixed"))
    out["sort-3-uneven"] = _base(
        "sort-3-uneven", "Sort 12, 8 and 4 blocks into three regions sized to their counts",
        size=48, blocks=_classes([12, 8, 4]), goals=_sort_goals([(-10.0, 6.0), (12.0, 10.0), (8.0, -13.0)],
                                                                [11.0, 8.0, 6.0]),
        # the same kicks: seed 3 needed 75,165 policy steps without them, about the 60 s limit
        # (benchmarks/generality.md, "One campaign on the final code": 20/20 at 50,000 steps
        # with them against 19/20; seed 3 solved at 6,333 steps)
        planner=_planner(60, kick_after_steps=2000, kick_move="mixed"))
    out["sort-5-classes"] = _base(
        "sort-5-classes", "Sort 5 colours x 6 blocks into five regions on a ring",
        size=44, blocks=_classes([6] * 5), goals=_sort_goals(_ring(5, 12.0, math.pi / 2), [6.0] * 5),
        planner=_planner(90))
    out["sort-6-classes"] = _base(
        "sort-6-classes", "Sort 6 colours x 6 blocks (pf 0.34) into six regions on a 3 x 2 grid",
        size=45, blocks=_classes([6] * 6),
        goals=_sort_goals([(x, y) for y in (-9.5, 9.5) for x in (-13.0, 0.0, 13.0)], [6.0] * 6),
        planner=_planner(120))
    out["sort-8-classes"] = _base(
        "sort-8-classes", "Sort 8 colours x 5 blocks into eight regions on a ring",
        size=52, blocks=_classes([5] * 8), goals=_sort_goals(_ring(8, 15.0), [5.5] * 8),
        planner=_planner(120))
    return out


def mixed_sizes() -> dict[str, dict]:
    blocks = ([{"class": "big", "size": [6.0, 6.0]} for _ in range(8)]
              + [{"class": "long", "size": [6.0, 3.0]} for _ in range(8)]
              + [{"class": "small", "size": [3.0, 3.0]} for _ in range(12)])
    data = _base(
        "sort-mixed-sizes", "Sort 8 big (6 x 6), 8 long (6 x 3) and 12 small (3 x 3) blocks into three regions",
        size=44, blocks={"size": [4.0, 4.0], "list": blocks},
        goals=[{"blocks": {"class": c}, "type": "euclidean", "points": [[x, y, 0.0]], "weights": [1, 1, 0],
                "tolerance": t} for c, x, y, t in (("big", -9.0, 8.0, 9.0), ("long", 10.0, 8.0, 8.0),
                                                   ("small", 0.0, -11.0, 7.0))],
        planner=_planner(90))
    return {"sort-mixed-sizes": data}


def scale() -> dict[str, dict]:
    out = {}
    for n, k, size, limit in ((100, 4, 100, 120), (200, 4, 150, 600), (300, 6, 180, 600)):
        name = f"sort-{n}"
        r = size / 4.0
        pts = [(r, r), (-r, r), (-r, -r), (r, -r)] if k == 4 else [(x, y) for y in (-r, r)
                                                                      for x in (-1.3 * r, 0.0, 1.3 * r)]
        tol = r if k == 4 else 0.62 * r
        # sort-300: the paper's cost packs each class towards its point and walls in blocks of
        # other classes (270/300 at goal after 600 s); with a dead zone of half the tolerance the
        # search stops packing a class once inside it (benchmarks/generality.md)
        extra = {"region_dead_zone": 0.5} if n == 300 else {}
        out[name] = _base(
            name, f"Sort {k} colours x {n // k} blocks ({n} blocks) on a {size} x {size} table",
            size=size, blocks=_classes([n // k] * k), goals=_sort_goals(pts, [round(tol, 3)] * k),
            planner=_planner(limit, greedy_distance=50, random_distance=25, greedy_probability=0.75, **extra))
    return out


HEADER = """\
Generality suite: {description}.
GENERATED by problems/suite/generate.py -- edit that, not this file."""


def suite() -> dict[str, dict]:
    """File stem -> problem data, for every suite problem."""
    out: dict[str, dict] = {}
    for part in (singulate, separate, reposition, arrange, sort, mixed_sizes, scale):
        out.update(part())
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check that the files are up to date")
    parser.add_argument("--out", type=Path, default=HERE, help="folder to write (default: this one)")
    args = parser.parse_args(argv)
    files = {f"{stem}.yaml": (data, HEADER.format(description=data["description"]))
             for stem, data in suite().items()}
    changed = sync_problem_files(files, args.out, check=args.check)
    if args.check and changed:
        print(f"stale or missing: {', '.join(changed)} (run python problems/suite/generate.py)", file=sys.stderr)
        return 1
    for fname in [] if args.check else changed:
        print(f"wrote {args.out / fname}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
