"""Do plans shortened after TERMINAL start as the loop's plans should? (``closed_loop.md``)

Plans PROBLEM from each seed's initial state as a closed-loop replan does (``--time-limit`` CPU
seconds, ``greedy_head_steps``, optionally ``head_random_candidates``; the problem's shortening
budget) and counts the solved plans, those shortened, and those whose first push, the one the
loop would send, is random. Run it on two trees to compare them (``PYTHONPATH=TREE``):

    python benchmarks/shortened_heads.py character-A --seeds 20
    python benchmarks/shortened_heads.py character-A --seeds 20 --head-random-candidates 16
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from rearrange_drake.core.planning.planner import Planner  # noqa: E402
from rearrange_drake.core.problem_file import load_problem  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("problem", help="a library name or a problem file")
    p.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1 (task and planning)")
    p.add_argument("--time-limit", type=float, default=3.0, help="CPU seconds per plan (the loop's replan budget)")
    p.add_argument("--greedy-head-steps", type=int, default=3, help="the loop's default")
    p.add_argument("--head-random-candidates", type=int, default=None)
    args = p.parse_args()
    problem = load_problem(args.problem)
    extra = {} if args.head_random_candidates is None else {"head_random_candidates": args.head_random_candidates}
    solved = shortened = random_head = random_head_shortened = 0
    for seed in range(args.seeds):
        r = Planner(problem.make_task(seed), clock=time.process_time).plan(
            seed=seed, time_limit_s=args.time_limit, greedy_head_steps=args.greedy_head_steps, **extra)
        if not r.solved:
            continue
        solved += 1
        random = not r.steps[0].push.greedy
        random_head += random
        if r.pushes_before_shortening is not None:
            shortened += 1
            random_head_shortened += random
    print(f"{problem.name}: {args.seeds} seeds, {solved} solved, {shortened} shortened; the first push is random in "
          f"{random_head} solved plans ({random_head_shortened} of the shortened)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
