"""The ``rearrange`` command line: ``plan``, ``problems`` and ``word``.

Exit codes: 0 solved (or done), 1 not solved within the limits, 2 bad input
(one line ``rearrange: error: ...`` on stderr, never a traceback), 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
from typing import Any, Sequence, TextIO

from .commands.options import (check_writable, int_at_least, non_negative_number, output_path, positive_number,
                               positive_seconds)
from .core.errors import InputError
from .core.initial_states import PlacementError

PROG = "rearrange"
EXIT_SOLVED, EXIT_UNSOLVED, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """A bad command line (reported like argparse errors, exit code 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors as one line and raises instead of exiting."""

    def error(self, message: str):  # noqa: D401 - argparse API
        sub = self.prog[len(PROG):].strip()
        raise UsageError(f"{sub}: {message}" if sub else message)


# --------------------------------------------------------------------------- option types
def _size(text: str) -> tuple[float, float]:
    parts = text.lower().replace("*", "x").split("x")
    try:
        w, h = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be WIDTHxHEIGHT, e.g. 420x310, got {text!r}") from None
    if not (math.isfinite(w) and math.isfinite(h) and w > 0 and h > 0):
        raise argparse.ArgumentTypeError(f"must be two positive numbers, got {text!r}")
    return w, h


def _colors(text: str) -> list[str]:
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names:
        raise argparse.ArgumentTypeError("must name at least one colour, e.g. red,blue")
    return names


# --------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    from .core.planning import ALGORITHMS
    from .core.surrogate.registry import ENGINES

    parser = _Parser(prog=PROG, description="Plan large-scale multi-object rearrangement by pushing "
                                            "(Huang, Jia, Mason, ICRA 2019).")
    subs = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    subs.required = True

    p = subs.add_parser("plan", help="plan pushes for a problem (file or library name)",
                        description="Plan pushes that rearrange the blocks of PROBLEM. Exit code 0 when "
                                    "solved, 1 when not solved within the limits, 2 for bad input.")
    p.add_argument("problem", metavar="PROBLEM", help="problem YAML file or library name (see `rearrange problems`)")
    p.add_argument("--algorithm", choices=tuple(ALGORITHMS), default="ils",
                   help="iterated local search (default) or the plain epsilon-greedy policy")
    p.add_argument("--engine", choices=tuple(ENGINES), default="quasistatic",
                   help="push simulator used for planning (default: quasistatic surrogate)")
    p.add_argument("--time-limit", type=positive_seconds, metavar="S",
                   help="planning time limit in seconds (default: the problem's planner.time_limit_s)")
    p.add_argument("--seed", type=int_at_least(0), default=0, metavar="N",
                   help="seed of the random initial state and of the planner (default 0)")
    p.add_argument("--max-iterations", type=int_at_least(1), metavar="N",
                   help="stop after N policy steps (with a generous time limit: deterministic for a seed)")
    p.add_argument("--reorder-turn-cost", type=non_negative_number("metres per radian"), metavar="M_PER_RAD",
                   help="reorder the plan's commuting pushes to cut the robot's transit, a radian of fence turn "
                        "counted as M_PER_RAD metres (0.35 for the Drake arm; default: the problem's "
                        "planner.reorder_turn_cost_m_per_rad, null: the search's order)")
    p.add_argument("--out", type=output_path, metavar="PLAN.json", help="write the plan as JSON")
    p.add_argument("--states", action="store_true", help="include the predicted state after each push in --out")
    p.add_argument("--render", type=output_path, metavar="OUT.png",
                   help="draw the initial and final states (and the pusher path) as a PNG")
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress or warm-up lines on stderr; only the summary line")
    p.set_defaults(func=cmd_plan)

    p = subs.add_parser("problems", help="list the problem library",
                        description="List the problems of the shipped library.")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.set_defaults(func=cmd_problems)

    from . import commands
    for name in commands.MODULES:
        importlib.import_module(f"{commands.__name__}.{name}").register(subs)
    importlib.import_module(f"{commands.__name__}.hardware_sim").register(subs)

    p = subs.add_parser("word", help="write a word-arrangement problem file",
                        description="Write a problem that arranges blocks into TEXT (real-world scale; the "
                                    "file is in mm).")
    p.add_argument("text", metavar="TEXT", help="the word(s), e.g. IcRa")
    p.add_argument("--out", type=output_path, required=True, metavar="FILE.yaml", help="problem file to write")
    p.add_argument("--colors", type=_colors, metavar="C1,C2,...",
                   help="letter colours, cycled (names like red,blue or #rrggbb)")
    p.add_argument("--workspace", type=_size, default=(420.0, 310.0), metavar="WxH",
                   help="workspace size in --units (default 420x310 mm)")
    p.add_argument("--units", choices=("mm", "cm", "m"), default="mm",
                   help="unit of --workspace and --block-size (default mm; the file is written in mm)")
    p.add_argument("--block-size", type=positive_number("length units"), metavar="L",
                   help="block side in --units (default 25.4 mm)")
    p.add_argument("--name", help="problem name (default word-<text>)")
    p.set_defaults(func=cmd_word)
    return parser


# --------------------------------------------------------------------------- progress display
class Progress:
    """A live one-line display on a TTY (carriage-return updated); on other streams a
    line every ``interval_s`` seconds."""

    def __init__(self, stream: TextIO, total: int, *, enabled: bool = True, interval_s: float = 5.0):
        self.stream = stream
        self.total = total
        self.enabled = enabled
        self.tty = enabled and hasattr(stream, "isatty") and stream.isatty()
        self.interval_s = interval_s
        self._last = 0.0
        self._width = 0

    def __call__(self, p: Any) -> None:
        if not self.enabled:
            return
        line = (f"{p.elapsed_s:7.1f} s  cost {p.cost:10.3f}  at goal {p.at_goal}/{self.total}  "
                f"pushes {p.pushes}  steps {p.iterations}")
        if self.tty:
            pad = max(0, self._width - len(line))
            self.stream.write("\r" + line + " " * pad)
            self._width = len(line)
            self.stream.flush()
        elif p.elapsed_s - self._last >= self.interval_s:
            self._last = p.elapsed_s
            self.stream.write(line + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0


# --------------------------------------------------------------------------- commands
def cmd_plan(args: argparse.Namespace) -> int:
    from .core.planning import Planner
    from .core.problem_file import load_problem

    for opt, path in (("--out", args.out), ("--render", args.render)):
        if path is not None:
            check_writable(path, opt)
    problem = load_problem(args.problem)
    if args.reorder_turn_cost is not None:
        problem = problem.with_planner(reorder_turn_cost_m_per_rad=args.reorder_turn_cost)
    task = problem.make_task(args.seed)
    try:
        planner = Planner(task, algorithm=args.algorithm, engine=args.engine)
    except ImportError as exc:
        raise InputError("", "--engine", f"{args.engine} is not available: {exc}") from None
    info = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    info(f"{problem.name}: {problem.num_blocks} blocks, {args.algorithm} on {planner.engine.name}, seed {args.seed}")
    compile_s = planner.warmup()
    what = ("kernels " + ("compiled" if compile_s > 5.0 else "loaded") if planner.engine.name == "quasistatic"
            else f"{planner.engine.name} engine set up")  # only the surrogate has push kernels
    info(f"{what} in {compile_s:.2f} s (not counted in planning time)")

    progress = Progress(sys.stderr, planner.engine.goals.num_constrained, enabled=not args.quiet)
    try:
        result = planner.plan(seed=args.seed, time_limit_s=args.time_limit, max_iterations=args.max_iterations,
                              keep_states=args.states,
                              progress=progress)
    finally:
        progress.close()

    if args.out is not None:
        from .core.files import write_json_atomic
        from .core.plan_io import plan_to_json

        write_json_atomic(plan_to_json(result, task, include_states=args.states), args.out)
        info(f"wrote {args.out}")
    if args.render is not None:
        from .core.render import render_task

        status = "solved" if result.solved else "not solved"
        render_task(task, result.initial_state, result.final_state, args.render, pushes=result.steps,
                    title=f"{problem.name} (seed {args.seed}, {args.algorithm}): {status}, "
                          f"{result.planning_time_s:.2f} s")
        info(f"wrote {args.render}")

    busy_s = result.planning_time_s + result.shortening_time_s
    rate = result.rollouts / busy_s if busy_s > 0 else 0.0
    shortened = ("" if result.pushes_before_shortening is None else
                 f" ({result.pushes_before_shortening} before {result.shortening_time_s:.2f} s of shortening)")
    if result.reorder is not None:
        r = result.reorder
        info(f"reordered {r.moves} pushes in {result.reorder_time_s:.2f} s: transit {r.transit_before:.0f} -> "
             f"{r.transit_after:.0f} {problem.units.length} (fence turns counted at "
             f"{problem.planner.reorder_turn_cost_m_per_rad} m per rad)")
    print(f"{'solved' if result.solved else 'NOT solved'}: {problem.name} seed {args.seed}, "
          f"{result.objects_at_goal}/{result.num_objects} objects at goal, {result.num_pushes} pushes{shortened}, "
          f"cost {result.cost:.3f}, planning {result.planning_time_s:.2f} s, {rate:.0f} rollouts/s", flush=True)
    return EXIT_SOLVED if result.solved else EXIT_UNSOLVED


def cmd_problems(args: argparse.Namespace) -> int:
    from .core.library import format_library_table, library_table

    rows = library_table()
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(format_library_table(rows))
    return EXIT_SOLVED


_MM_PER = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


def cmd_word(args: argparse.Namespace) -> int:
    from .core.problem_file import parse_problem
    from .core.words import make_word_problem, write_problem

    check_writable(args.out, "--out")
    scale = _MM_PER[args.units]
    kwargs: dict[str, Any] = {"workspace_mm": (args.workspace[0] * scale, args.workspace[1] * scale)}
    if args.colors is not None:
        kwargs["colors"] = args.colors
    if args.block_size is not None:
        kwargs["block_mm"] = args.block_size * scale
    if args.name is not None:
        kwargs["name"] = args.name
    data = make_word_problem(args.text, **kwargs)
    write_problem(data, args.out)
    problem = parse_problem(data, source=str(args.out))
    print(f"wrote {args.out}: {problem.name}, {problem.num_blocks} blocks in {len({b.cls for b in problem.blocks})} "
          f"letters, packing factor {problem.packing_factor:.2f}")
    return EXIT_SOLVED


# --------------------------------------------------------------------------- entry point
def _error(message: str) -> int:
    line = " ".join(str(message).split())  # one line, whatever the message
    print(f"{PROG}: error: {line}", file=sys.stderr, flush=True)
    return EXIT_INPUT


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        return _error(str(exc))
    except SystemExit as exc:  # --help
        return exc.code if isinstance(exc.code, int) else 0
    try:
        return args.func(args)
    except PlacementError as exc:  # a seed whose initial state cannot be placed: this run's failure
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr, flush=True)
        return EXIT_UNSOLVED
    except InputError as exc:  # includes ProblemError
        return _error(str(exc))
    except ValueError as exc:
        return _error(str(exc))
    except KeyboardInterrupt:
        try:
            sys.stderr.write(f"\n{PROG}: interrupted\n")
            sys.stderr.flush()
        except Exception:
            pass
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
