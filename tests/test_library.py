"""The shipped problem library (paper section VI), the block font, words and the table."""

from __future__ import annotations

import importlib.util
import os
import string

import numpy as np
import pytest
import yaml

from rearrange_drake.core import font
from rearrange_drake.core.errors import ProblemError
from rearrange_drake.core.geometry import box_corners
from rearrange_drake.core.library import format_library_table, library_table
from rearrange_drake.core.data_paths import library_dir
from rearrange_drake.core.colors import NAMED_COLORS
from rearrange_drake.core.problem_file import library_names, load_problem, parse_problem
from rearrange_drake.core.words import make_character_problem, make_word_problem, write_problem

LETTERS = [f"character-{c}" for c in string.ascii_uppercase]
PAPER = ["singulate-33", "separate-25", "sorting-24", "sorting-100", "sorting-32", "word-icra"]


@pytest.fixture(scope="module")
def problems():
    return {name: load_problem(name) for name in library_names()}


def test_library_has_every_paper_problem():
    assert set(library_names()) == set(PAPER + LETTERS)


@pytest.mark.parametrize("name", PAPER + LETTERS)
def test_every_file_loads_and_has_a_description(name):
    path = library_dir() / f"{name}.yaml"
    text = path.read_text(encoding="utf-8")
    assert text.startswith("#"), "comment header naming the source in the paper"
    assert "paper section VI" in text.split("\nname:")[0]
    p = load_problem(str(path))
    assert p.name == name
    assert p.description


# (blocks, packing factor) as the paper states them (section VI-A, Tables II-IV)
@pytest.mark.parametrize("name, blocks, pf", [
    ("singulate-33", 33, 0.41), ("separate-25", 25, 0.31), ("sorting-24", 24, 0.30),
    ("sorting-100", 100, 0.11), ("sorting-32", 32, 0.20), ("word-icra", 32, 0.20),
])
def test_block_counts_and_packing_factors(problems, name, blocks, pf):
    p = problems[name]
    assert p.num_blocks == blocks
    assert p.packing_factor == pytest.approx(pf, abs=0.01)


def test_letters_have_3_to_13_blocks_and_max_pf_016(problems):
    counts = {n: problems[n].num_blocks for n in LETTERS}
    assert all(3 <= c <= 13 for c in counts.values()), counts
    assert max(problems[n].packing_factor for n in LETTERS) == pytest.approx(0.16, abs=0.01)
    assert max(counts.values()) == 13


def test_word_icra_colours(problems):
    p = problems["word-icra"]
    per_class = {}
    for b in p.blocks:
        per_class.setdefault((b.cls, b.color), 0)
        per_class[(b.cls, b.color)] += 1
    assert per_class == {("L0-I", NAMED_COLORS["blue"]): 9, ("L1-c", NAMED_COLORS["yellow"]): 6,
                         ("L2-R", NAMED_COLORS["red"]): 10, ("L3-a", NAMED_COLORS["green"]): 7}
    for spec in p.goal_specs:
        assert spec.kind == "assignment" and spec.selector == "class"
        assert spec.weights == (1.0, 1.0, 31.75) and spec.tolerance == 3.0


def test_sorting_classes(problems):
    for name, per in (("sorting-24", 6), ("sorting-100", 25), ("sorting-32", 8)):
        p = problems[name]
        counts = {c: sum(b.cls == c for b in p.blocks) for c in ("red", "blue", "yellow", "green")}
        assert counts == dict.fromkeys(counts, per), name
        points = {tuple(np.round(g.points[0, :2], 3)) for g in p.goal_specs}
        assert len(points) == 4, "one quadrant per colour"


@pytest.mark.parametrize("name", PAPER + LETTERS)
def test_goals_inside_the_inner_region(problems, name):
    """Every goal point lies in the workspace; goal blocks at theta 0 fit inside the inner region."""
    p = problems[name]
    xmin, xmax, ymin, ymax = p.workspace.inner_bounds
    size = p.blocks[0].size
    for spec in p.goal_specs:
        for pt in spec.points:
            if spec.tolerance < min(size):  # a precise goal: the block itself must fit
                c = box_corners(pt, size)
                assert xmin <= c[:, 0].min() and c[:, 0].max() <= xmax, (name, pt)
                assert ymin <= c[:, 1].min() and c[:, 1].max() <= ymax, (name, pt)
            else:
                assert xmin <= pt[0] <= xmax and ymin <= pt[1] <= ymax, (name, pt)


def test_goal_resolution(problems):
    task = problems["singulate-33"].make_task(0)
    target, rest = task.goals
    assert len(target.block_ids) == 1 and len(rest.block_ids) == 32 and rest.unlimited
    centre = np.hypot(task.initial_state[:, 0], task.initial_state[:, 1])
    assert target.block_ids[0] == int(np.argmin(centre))
    sep = problems["separate-25"].make_task(0).goals[0]
    assert sep.slots.shape == (25, 3) and not sep.unlimited
    assert sorted(set(np.round(sep.slots[:, 0], 6))) == [-15, -7.5, 0, 7.5, 15]


# planner parameters: paper section VI-B (simulation) and VI-D (real world)
@pytest.mark.parametrize("name, d_g, d_r, greedy, limit", [
    ("singulate-33", 20, 8, 0.85, 20), ("separate-25", 20, 4, 0.999, 20), ("character-A", 20, 4, 0.999, 20),
    ("sorting-24", 20, 4, 0.85, 30), ("sorting-100", 50, 25, 0.75, 600),
    ("sorting-32", 100, 50, 0.75, 120), ("word-icra", 100, 25, 0.9999, 120),
])
def test_planner_parameters(problems, name, d_g, d_r, greedy, limit):
    pp = problems[name].planner
    assert (pp.velocity_set, pp.rho0) == ("nesw", 1.7)
    assert (pp.greedy_distance, pp.random_distance, pp.greedy_probability, pp.time_limit_s) == \
        (d_g, d_r, greedy, limit)


def test_units_and_pushers(problems):
    for name, p in problems.items():
        if name in ("sorting-32", "word-icra"):
            assert (p.units.length, p.units.meters_per_unit) == ("mm", 0.001)
            assert (p.pusher.shape, p.pusher.length) == ("fence", 19.05)
            assert p.blocks[0].size == (25.4, 25.4)
            assert (p.workspace.width, p.workspace.height, p.workspace.out_of_bounds) == (420, 310, 20)
        else:
            assert (p.units.length, p.units.meters_per_unit, p.units.angle) == ("unit", 0.00635, "deg")
            assert p.blocks[0].size == (4, 4)
            assert p.workspace.out_of_bounds == 2
            expected = ("square", 0.5, 0.5) if name == "separate-25" else ("fence", 3, 0.5)
            assert (p.pusher.shape, p.pusher.length, p.pusher.thickness) == expected


# --------------------------------------------------------------------------- font
def test_font_glyphs():
    for ch, rows in font.FONT.items():
        assert len(rows) == font.GLYPH_HEIGHT and all(len(r) == font.GLYPH_WIDTH for r in rows), ch
    for ch in string.ascii_uppercase:
        assert 3 <= font.block_count(ch) <= 13, ch
    assert [font.block_count(c) for c in "IcRa"] == [9, 6, 10, 7]
    assert all(r[0] == "." * font.GLYPH_WIDTH for c, r in font.FONT.items() if c.islower())


def test_character_goals_match_font(problems):
    p = problems["character-A"]
    pts = p.goal_specs[0].points
    expected = sorted((4 * x, 4 * y) for x, y in font.glyph_offsets("A"))
    assert sorted(map(tuple, np.round(pts[:, :2], 9))) == expected
    assert np.all(pts[:, 2] == 0)
    assert p.goal_specs[0].weights == (1, 1, 5) and p.goal_specs[0].tolerance == 0.1


# --------------------------------------------------------------------------- words
def test_make_word_problem_round_trips():
    data = make_word_problem("I ca")
    p = parse_problem(data, source="mem")
    assert p.num_blocks == 9 + 6 + 7
    again = yaml.safe_load(yaml.safe_dump(data))
    assert again == data
    assert parse_problem(again, source="mem").goal_specs[0].points.tolist() == p.goal_specs[0].points.tolist()
    assert [spec.selector_value for spec in p.goal_specs] == ["L0-I", "L1-c", "L2-a"]


def test_make_word_problem_layout():
    data = make_word_problem("IcRa", name="w")
    p = parse_problem(data, source="mem")
    assert p.packing_factor == pytest.approx(32 * 25.4 ** 2 / (380 * 270))
    centres = []
    for spec in p.goal_specs:
        pts = spec.points[:, :2]
        # block aligned: coordinates on a 25.4 mm lattice, offset per letter
        rel = (pts - pts[0]) / 25.4
        assert np.allclose(rel, np.round(rel))
        centres.append(pts.mean(axis=0))
    # a diagonal baseline: each letter one block lower than the last
    tops = [spec.points[:, 1].max() for spec in p.goal_specs]
    assert tops[0] - tops[2] == pytest.approx(2 * 25.4)
    assert [c[0] for c in centres] == sorted(c[0] for c in centres)


def test_make_word_problem_colours_cycle():
    data = make_word_problem("HIHI", colors=["red", "#123456"])
    assert [c["color"] for c in data["blocks"]["classes"]] == [NAMED_COLORS["red"], "#123456"] * 2


def test_make_word_problem_rejects_unknown_character():
    with pytest.raises(ProblemError, match=r"^word 'Ic!a': text\[2\]: character '!' is not in the font"):
        make_word_problem("Ic!a")


def test_make_word_problem_rejects_unknown_colour():
    with pytest.raises(ProblemError, match="unknown colour 'mauve'"):
        make_word_problem("HI", colors=["mauve"])


def test_make_word_problem_rejects_word_too_wide():
    with pytest.raises(ProblemError, match=r"does not fit the 380 x 270 mm inner region"):
        make_word_problem("HELLO")


def test_make_word_problem_rejects_too_many_blocks():
    with pytest.raises(ProblemError, match=r"at most 0.45 can be placed"):
        make_word_problem("NM", workspace_mm=(200.0, 180.0), diagonal_step_mm=0.0, letter_gap_mm=0.0,
                          margin_mm=0.0)


def test_make_word_problem_rejects_empty_text():
    with pytest.raises(ProblemError, match="no letters"):
        make_word_problem("  ")


def test_make_character_problem_rejects_space():
    with pytest.raises(ProblemError):
        make_character_problem(" ")


def test_write_problem_atomic_and_validated(tmp_path):
    data = make_word_problem("Ha")
    path = write_problem(data, tmp_path / "ha.yaml", header="a test word")
    assert path.read_text().startswith("# a test word\n")
    assert load_problem(str(path)).num_blocks == 11 + 7
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ha.yaml"]  # no temporary file left
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask  # the shared atomic writer: not mkstemp's 0600
    bad = dict(data, workspace={"size": [420, 310]})
    with pytest.raises(ProblemError, match=r"bad\.yaml: workspace\.out_of_bounds: missing required key"):
        write_problem(bad, tmp_path / "bad.yaml")
    assert not (tmp_path / "bad.yaml").exists()


def test_generated_files_are_up_to_date(tmp_path):
    spec = importlib.util.spec_from_file_location("generate", library_dir() / "generate.py")
    generate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generate)
    assert generate.main(["--check"]) == 0
    assert generate.main(["--out", str(tmp_path)]) == 0
    assert generate.main(["--out", str(tmp_path), "--check"]) == 0  # idempotent
    for f in tmp_path.iterdir():
        assert f.read_text() == (library_dir() / f.name).read_text(), f.name


# --------------------------------------------------------------------------- table
def test_library_table():
    rows = library_table()
    by_name = {r["name"]: r for r in rows}
    assert set(by_name) == set(library_names())
    assert by_name["singulate-33"] == {
        "name": "singulate-33", "num_blocks": 33, "packing_factor": 0.41, "num_classes": 1, "units": "unit",
        "description": by_name["singulate-33"]["description"]}
    assert by_name["sorting-100"]["packing_factor"] == 0.11
    assert by_name["word-icra"]["num_classes"] == 4 and by_name["word-icra"]["units"] == "mm"
    assert all(r["packing_factor"] == round(r["packing_factor"], 2) for r in rows)


def test_format_library_table():
    rows = [{"name": "a", "num_blocks": 5, "packing_factor": 0.1, "num_classes": 1, "units": "mm",
             "description": "short"},
            {"name": "longer-name", "num_blocks": 100, "packing_factor": 0.456, "num_classes": 12,
             "units": "unit", "description": "d"}]
    lines = format_library_table(rows).splitlines()
    assert len(lines) == 3
    assert lines[0].split() == ["name", "blocks", "pf", "classes", "units", "description"]
    assert "0.10" in lines[1] and "0.46" in lines[2]
    # columns aligned: the units column starts at the same place in every line
    starts = {line.index(u) for line, u in zip(lines, ("units", "mm", "unit"))}
    assert len(starts) == 1
    assert format_library_table([]).split() == lines[0].split()
