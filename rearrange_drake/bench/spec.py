"""What a campaign runs: trial specifications and their keys.

A trial is one (problem, algorithm, seed). Trial N of every algorithm uses seed N, so
ILS and epsilon-greedy face the same initial state. The pooled problem ``character``
takes the 26 letters in turn: trial N plans ``character-<LETTERS[N % 26]>``.
"""

from __future__ import annotations

import string
from dataclasses import asdict, dataclass, field
from typing import Any

from ..core.errors import InputError
from ..core.planning.planner import ALGORITHMS
from ..core.problem_file import library_names, resolve_problem_path

PAPER_PROBLEMS = ("singulate-33", "separate-25", "character", "sorting-24", "sorting-100")
LETTERS = string.ascii_uppercase
POOLED = {"character": tuple(f"character-{c}" for c in LETTERS)}


@dataclass(frozen=True)
class TrialSpec:
    """One trial. ``problem`` is the campaign's problem name (``character`` for the
    pooled letters), ``problem_file`` the file actually planned (a library name or a
    path), ``letter`` the character for pooled trials. ``settings`` are the planner
    settings shared by every trial of the campaign (see :func:`campaign_settings`)."""

    problem: str
    problem_file: str
    algorithm: str
    seed: int
    letter: str | None = None
    settings: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    @property
    def key(self) -> str:
        """Unique name of the trial within a campaign."""
        return f"{self.problem}/{self.algorithm}/{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrialSpec":
        return cls(**d)


def check_problems(names: list[str]) -> list[str]:
    """Validate problem names (library names, ``character``, or YAML paths)."""
    out = []
    for name in names:
        if name in POOLED:
            out.append(name)
            continue
        try:
            resolve_problem_path(name)
        except InputError:
            known = ", ".join(sorted(set(library_names()) | set(POOLED)))
            raise InputError("", "--problems", f"unknown problem {name!r} (known: {known}; or a YAML file path)")
        out.append(name)
    if len(set(out)) != len(out):
        raise InputError("", "--problems", "a problem is listed twice")
    return out


def check_algorithms(names: list[str]) -> list[str]:
    for a in names:
        if a not in ALGORITHMS:
            raise InputError("", "--algorithms", f"unknown algorithm {a!r} (choose from {', '.join(ALGORITHMS)})")
    if len(set(names)) != len(names):
        raise InputError("", "--algorithms", "an algorithm is listed twice")
    return list(names)


def trial_specs(problems: list[str], algorithms: list[str], seeds: list[int],
                settings: dict[str, Any]) -> list[TrialSpec]:
    """All trials of a campaign, ordered so that a partial campaign covers every
    problem and algorithm evenly (seed-major)."""
    specs = []
    for seed in seeds:
        for problem in problems:
            letter = None
            pfile = problem
            if problem in POOLED:
                pfile = POOLED[problem][seed % len(POOLED[problem])]
                letter = pfile.rsplit("-", 1)[-1]
            for algorithm in algorithms:
                specs.append(TrialSpec(problem, pfile, algorithm, seed, letter, dict(settings)))
    return specs
