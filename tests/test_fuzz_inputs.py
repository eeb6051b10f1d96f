"""Fuzzing the file readers: generated problem and scenario files (mutated keys, types,
sizes, nesting, aliases, unicode, huge and tiny numbers, corrupted text) must each end fast
with exit 0, 1 or 2 and a one-line message, never a traceback.

Seeded: a failing case names its seed, and ``_problem_text(seed)`` / ``_scenario_text(seed)``
rebuild its file. Problem files go through ``rearrange plan`` in process (a tiny iteration
cap); scenario files through the ``rearrange run`` loader and the station resolution
(nothing is simulated).
"""

from __future__ import annotations

import copy
import math
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from rearrange_drake.cli import main
from rearrange_drake.core.errors import InputError

REPO = Path(__file__).resolve().parents[1]
PROBLEM_CASES = 240
SCENARIO_CASES = 60
CASE_LIMIT_S = 5.0

BASE_PROBLEM = {
    "name": "fuzz",
    "units": {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"},
    "workspace": {"size": [40, 40], "out_of_bounds": 2},
    "pusher": {"shape": "fence", "length": 3, "thickness": 0.5},
    "blocks": {"size": [4, 4], "classes": [{"name": "red", "count": 3}, {"name": "blue", "count": 3}]},
    "initial": {"random": {"region": "inner"}},
    "goals": [
        {"blocks": {"class": "red"}, "type": "euclidean", "points": [[9, 0, 0]], "weights": [1, 1, 0],
         "tolerance": 9},
        {"blocks": {"class": "blue"}, "type": "assignment", "points": [[-9, -6, 0], [-9, 0, 0], [-9, 6, 0]],
         "weights": [1, 1, 0], "tolerance": 3},
    ],
    "planner": {"greedy_distance": 20, "random_distance": 4, "time_limit_s": 5},
}

ODD_VALUES = [0, -1, 1, 2, 3, 1e-300, -1e-300, 1e300, -1e300, 1e-9, 0.0001, 2 ** 63, -(2 ** 63), 10 ** 30,
              float("nan"), float("inf"), -float("inf"), True, False, None, "", "x", "red", "é€😀", "\x00",
              "1e-9", "0x10", "~", "null", "a" * 500, [], [1], [1, 2], [1, 2, 3], [[1, 2, 3]], [0, 0],
              [-4, 4], [1e9, 1e9], {}, {"a": 1}, {"random": {}}, {"poses": [[0, 0, 0]]}, [[0, 0, 0]] * 7,
              [None, None], ["a", "b"], 100000, 20000, 0.5, 45, 360, -360]
KEYS = ["name", "units", "length", "angle", "meters_per_unit", "workspace", "size", "out_of_bounds", "pusher",
        "shape", "length", "thickness", "blocks", "classes", "count", "list", "class", "initial", "random",
        "packed", "poses", "region", "packing_factor", "max_attempts", "goals", "type", "points", "weights",
        "tolerance", "planner", "greedy_distance", "time_limit_s", "surrogate", "step", "é", "", "bogus"]


def _paths(node, prefix=()):
    """Every (path, value) in a nested dict/list document."""
    yield prefix, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


def _set(doc, path, value):
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def _delete(doc, path):
    node = doc
    for p in path[:-1]:
        node = node[p]
    del node[path[-1]]


def _odd(rng: np.random.Generator):
    v = ODD_VALUES[int(rng.integers(len(ODD_VALUES)))]
    if rng.random() < 0.1:  # deep nesting
        for _ in range(int(rng.integers(2, 200))):
            v = [v]
    return copy.deepcopy(v)


def _mutate(doc, rng: np.random.Generator, mutations: int):
    for _ in range(mutations):
        paths = [p for p, _ in _paths(doc) if p]
        if not paths:
            return
        path = paths[int(rng.integers(len(paths)))]
        action = rng.random()
        try:
            if action < 0.55:
                _set(doc, path, _odd(rng))
            elif action < 0.7:
                _delete(doc, path)
            elif action < 0.85:
                node = doc
                for p in path[:-1]:
                    node = node[p]
                if isinstance(node, dict):
                    node[KEYS[int(rng.integers(len(KEYS)))]] = _odd(rng)
            else:  # a number scaled by an extreme factor
                node = doc
                for p in path[:-1]:
                    node = node[p]
                v = node[path[-1]]
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    node[path[-1]] = v * float(10.0 ** rng.integers(-12, 13))
        except (KeyError, IndexError, TypeError):
            pass


def _to_text(doc, rng: np.random.Generator) -> str:
    try:
        text = yaml.safe_dump(doc, allow_unicode=True, sort_keys=False)
    except (yaml.YAMLError, ValueError):
        text = repr(doc)
    r = rng.random()
    if r < 0.08:  # an alias bomb in one value
        bomb = "bomb: &b0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
            f"b{i}: &b{i} [{', '.join([f'*b{i - 1}'] * 9)}]\n" for i in range(1, 9))
        text = bomb + text.replace("name: fuzz", "name: *b8", 1)
    elif r < 0.16:  # truncated
        text = text[: int(rng.integers(len(text) + 1))]
    elif r < 0.22:  # a random byte flipped in
        i = int(rng.integers(len(text) + 1))
        text = text[:i] + chr(int(rng.integers(0, 0x2FF))) + text[i:]
    elif r < 0.26:  # a duplicate key
        text = text + "name: again\n"
    return text


def _problem_text(seed: int) -> str:
    rng = np.random.default_rng([seed, 20261216])
    doc = copy.deepcopy(BASE_PROBLEM)
    _mutate(doc, rng, int(rng.integers(1, 4)))
    return _to_text(doc, rng)


def _scenario_text(seed: int) -> str:
    rng = np.random.default_rng([seed, 1216])
    text = (REPO / "models" / "scenarios" / "tiny.yaml").read_text()
    doc = yaml.safe_load(text.replace("!FovDegrees ", "").replace("!Rpy ", ""))
    doc["problem"] = str(REPO / "models" / "problems" / "tiny-2.yaml")
    _mutate(doc, rng, int(rng.integers(1, 3)))
    text = _to_text(doc, rng)
    return text.replace("focal:\n", "focal: !FovDegrees\n").replace("rotation:\n", "rotation: !Rpy\n")


def _check_one_line(err: str, seed: int):
    assert "Traceback" not in err, f"seed {seed}: {err[-2000:]}"
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) <= 2, f"seed {seed}: {err[:2000]}"  # the error, and at most one note
    assert all(len(line) < 1000 for line in lines), f"seed {seed}: a message of {max(map(len, lines))} chars"


@pytest.mark.parametrize("block", range(8))
def test_generated_problem_files_end_fast_with_a_clear_outcome(block, tmp_path, capsys):
    per = PROBLEM_CASES // 8
    codes = []
    for seed in range(block * per, (block + 1) * per):
        path = tmp_path / f"fuzz-{seed}.yaml"
        path.write_text(_problem_text(seed), encoding="utf-8")
        t0 = time.perf_counter()
        code = main(["plan", str(path), "--quiet", "--time-limit", "0.5", "--max-iterations", "20",
                     "--seed", str(seed % 3)])
        dt = time.perf_counter() - t0
        out = capsys.readouterr()
        assert code in (0, 1, 2), f"seed {seed}: exit {code}"
        assert dt < CASE_LIMIT_S, f"seed {seed}: {dt:.1f} s"
        _check_one_line(out.err, seed)
        if code == 2:
            assert out.err.startswith("rearrange: error: "), f"seed {seed}: {out.err[:300]}"
        codes.append(code)
    assert 2 in codes  # the mutations do reach the checks


def test_generated_scenario_files_end_fast_with_a_clear_outcome(tmp_path):
    from rearrange_drake.commands.targets import load_target
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    outcomes = []
    for seed in range(SCENARIO_CASES):
        path = tmp_path / f"scenario-{seed}.yaml"
        path.write_text(_scenario_text(seed), encoding="utf-8")
        t0 = time.perf_counter()
        try:
            ResolveStationSpec(load_target(str(path)))
            outcomes.append("ok")
        except InputError as exc:
            text = str(exc)
            assert "\n" not in text and len(text) < 1000, f"seed {seed}: {text[:2000]}"
            outcomes.append("error")
        dt = time.perf_counter() - t0
        assert dt < CASE_LIMIT_S, f"seed {seed}: {dt:.1f} s"
    assert "error" in outcomes and "ok" in outcomes


def test_the_generator_is_seeded():
    assert _problem_text(5) == _problem_text(5) and _scenario_text(5) == _scenario_text(5)
    assert len({_problem_text(s) for s in range(20)}) > 15
    assert not math.isnan(len(_problem_text(0)))
