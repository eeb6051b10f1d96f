"""``rearrange report``: a Markdown report of a campaign shaped like the paper's
Tables II (ILS) and III (epsilon-greedy), with the paper's figures beside ours, and
plots like its Figures 2 and 3 (problems solved and objects at goal over time)."""

from __future__ import annotations

import io
import math
import os
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from ..core.files import write_bytes_atomic
from .spec import PAPER_PROBLEMS
from .stats import censored_quantile, wilson_interval

# The paper's Tables II and III (Huang, Jia, Mason, ICRA 2019): objects / packing factor,
# % objects at goal, success (its +- as printed). Run on an Intel i7-7820x, 16 threads.
PAPER = {
    "ils": {
        "singulate-33": ("1/33, 0.41", 99.73, "95% ± 2%", 95),
        "separate-25": ("25/25, 0.31", 100.0, "100% ± 0%", 100),
        "character": ("13/13, 0.16", 99.42, "96% ± 2%", 96),
        "sorting-24": ("24/24, 0.30", 99.66, "97% ± 2%", 97),
        "sorting-100": ("100/100, 0.10", 100.0, "100% ± 0%", 100),
    },
    "egreedy": {
        "singulate-33": ("1/33, 0.41", 99.81, "96% ± 2%", 96),
        "separate-25": ("25/25, 0.31", 100.0, "100% ± 0%", 100),
        "character": ("13/13, 0.16", 90.56, "54% ± 5%", 54),
        "sorting-24": ("24/24, 0.30", 95.585, "89% ± 3%", 89),
        "sorting-100": ("100/100, 0.10", 96.7, "60% ± 5%", 60),
    },
}
PAPER_MACHINE = "Intel i7-7820X, 8 cores / 16 threads (paper, section VI-A); Box2D simulation"
TABLE_NAME = {"ils": "Table II: ILS", "egreedy": "Table III: epsilon-greedy policy rollouts"}
ALGO_LABEL = {"ils": "ILS", "egreedy": "ε-greedy"}


def _groups(records: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    g: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        g[(r["problem"], r["algorithm"])].append(r)
    return g


def _problem_order(records: list[dict[str, Any]]) -> list[str]:
    names = {r["problem"] for r in records}
    return [p for p in PAPER_PROBLEMS if p in names] + sorted(names - set(PAPER_PROBLEMS))


def _fmt_time(t: float) -> str:
    if math.isnan(t):
        return "–"
    return "not solved" if math.isinf(t) else f"{t:.1f}"


def failed(r: dict[str, Any]) -> bool:
    """Whether a trial record is of a trial that failed with an error (it raised)."""
    return r.get("error") is not None


def summarize(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """The statistics of one (problem, algorithm) group of trial records.

    A trial that failed with an error counts as a trial not solved (in the success rate
    and the time quantiles); objects at goal, pushes and rollouts are over the trials
    that ran (``ran``)."""
    n = len(rs)
    ran = [r for r in rs if not failed(r)]
    solved = sum(bool(r["solved"]) for r in rs)
    lo, hi = wilson_interval(solved, n)
    times = [r["time_to_solve_s"] if r["solved"] else None for r in rs]
    frac = [r["objects_at_goal"] / r["num_objects"] for r in ran]
    objs = sorted({r["num_objects"] for r in ran})
    blocks = sorted({r["num_blocks"] for r in rs if r.get("num_blocks") is not None})
    pfs = sorted({r["packing_factor"] for r in rs if r.get("packing_factor") is not None})
    limits = [r["time_limit_s"] for r in rs if r.get("time_limit_s") is not None]
    return {
        "trials": n, "solved": solved, "rate": solved / n if n else math.nan, "wilson": (lo, hi),
        "errors": n - len(ran), "ran": len(ran),
        "objects_at_goal_pct": 100.0 * float(np.mean(frac)) if ran else math.nan,
        "median_time_s": censored_quantile(times, 0.5), "p90_time_s": censored_quantile(times, 0.9),
        "median_pushes": float(np.median([r["pushes"] for r in ran])) if ran else math.nan,
        "median_pushes_solved": float(np.median([r["pushes"] for r in ran if r["solved"]])) if solved else math.nan,
        "median_rollouts": float(np.median([r["rollouts"] for r in ran])) if ran else math.nan,
        **_plan_lengths([r for r in ran if r["solved"]]),
        "time_limit_s": max(limits) if limits else math.nan,
        "objects": objs, "blocks": blocks, "pf": pfs,
        "peak_rss_mb": max(r.get("peak_rss_mb", 0.0) for r in rs),
        "letters": sorted({r["letter"] for r in rs if r.get("letter")}),
    }


def _plan_lengths(rs: list[dict[str, Any]]) -> dict[str, float]:
    """Plan length and pusher path over solved trials (records that carry them)."""
    def quantile(key: str, q: float, rows) -> float:
        v = [r[key] for r in rows if r.get(key) is not None]
        return float(np.quantile(v, q)) if v else math.nan

    with_path = [r for r in rs if r.get("path_push") is not None]
    return {
        "p90_pushes_solved": quantile("pushes", 0.9, rs),
        "median_path_solved": (float(np.median([r["path_push"] + r["path_transit"] for r in with_path]))
                               if with_path else math.nan),
        "median_transit_solved": quantile("path_transit", 0.5, with_path),
        "median_pushes_before_shortening": quantile("pushes_before_shortening", 0.5, rs),
        "median_shortening_s": quantile("shortening_time_s", 0.5, with_path),
    }


def _lengths_table(algorithm: str, problems: list[str], groups) -> list[str]:
    """Plan length and pusher path (length units of each problem) over solved trials."""
    rows = []
    for p in problems:
        rs = groups.get((p, algorithm))
        if not rs:
            continue
        s = summarize(rs)
        if math.isnan(s["median_path_solved"]):
            continue
        rows.append(f"| {p} | {s['solved']} | {_fmt_count(s['median_pushes_solved'])} | "
                    f"{_fmt_count(s['p90_pushes_solved'])} | {_fmt_count(s['median_pushes_before_shortening'])} | "
                    f"{_fmt_count(s['median_path_solved'])} | {_fmt_count(s['median_transit_solved'])} | "
                    f"{_fmt_time(s['median_shortening_s'])} |")
    if not rows:
        return []
    return ["", f"Plan length and pusher path, {ALGO_LABEL.get(algorithm, algorithm)} "
            "(solved trials; path in each problem's length units: pushing plus transit between pushes):", "",
            "| problem | solved | median pushes | p90 pushes | median pushes before shortening | "
            "median path | median transit | median shortening (s) |",
            "|---|---|---|---|---|---|---|---|", *rows]


def _fmt_count(v: float) -> str:
    return "–" if math.isnan(v) else f"{v:.0f}"


def _objects_cell(s: dict[str, Any]) -> str:
    def span(v: list, fmt: str) -> str:
        if not v:
            return "–"
        return format(v[0], fmt) if len(v) == 1 else f"{format(v[0], fmt)}–{format(v[-1], fmt)}"

    return f"{span(s['objects'], '')}/{span(s['blocks'], '')}, {span(s['pf'], '.2f')}"


def _pct(v: float) -> str:
    return "–" if math.isnan(v) else f"{v:.2f}%"


def _table(algorithm: str, problems: list[str], groups) -> list[str]:
    lines = [f"### {TABLE_NAME.get(algorithm, algorithm)}", "",
             "| problem | objects, pf (ours) | objects, pf (paper) | % objects at goal (ours / paper) | "
             "success (ours) [95% Wilson] | success (paper) | time to solve median / p90 (s) | "
             "median pushes (all / solved) | median rollouts | trials | limit (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for p in problems:
        rs = groups.get((p, algorithm))
        if not rs:
            continue
        s = summarize(rs)
        paper = PAPER.get(algorithm, {}).get(p)
        lo, hi = s["wilson"]
        succ = f"**{100 * s['rate']:.0f}%** ({s['solved']}/{s['trials']}) [{100 * lo:.0f}%, {100 * hi:.0f}%]"
        trials = f"{s['trials']} ({s['errors']} failed with an error)" if s["errors"] else f"{s['trials']}"
        lines.append(
            f"| {p} | {_objects_cell(s)} | {paper[0] if paper else '–'} | "
            f"{_pct(s['objects_at_goal_pct'])} / {f'{paper[1]:.2f}%' if paper else '–'} | {succ} | "
            f"{paper[2] if paper else '–'} | {_fmt_time(s['median_time_s'])} / {_fmt_time(s['p90_time_s'])} | "
            f"{_fmt_count(s['median_pushes'])} / {_fmt_count(s['median_pushes_solved'])} | "
            f"{_fmt_count(s['median_rollouts'])} | "
            f"{trials} | {'–' if math.isnan(s['time_limit_s']) else format(s['time_limit_s'], 'g')} |")
    return lines + _lengths_table(algorithm, problems, groups)


def _verdicts(problems: list[str], groups) -> list[str]:
    out = []
    for p in problems:
        for a in ("ils", "egreedy"):
            rs = groups.get((p, a))
            paper = PAPER.get(a, {}).get(p)
            if not rs or not paper:
                continue
            s = summarize(rs)
            lo, hi = s["wilson"]
            target = paper[3] / 100.0
            rate = s["rate"]
            if rate >= target:
                word = ("at or above the paper's {t}% (not significantly: the interval contains it)" if lo < target
                        else "above the paper's {t}% (significantly: the whole interval lies above it)")
            else:
                word = ("below the paper's {t}% (not significantly: the interval contains it)" if hi >= target
                        else "below the paper's {t}% (significantly: the whole interval lies below it)")
            out.append(f"- {p}, {ALGO_LABEL[a]}: {100 * rate:.0f}% ({s['solved']}/{s['trials']}, 95% interval "
                       f"[{100 * lo:.0f}%, {100 * hi:.0f}%]), " + word.format(t=paper[3]) + ".")
    return out


def _failed_section(errored: list[dict[str, Any]], most: int = 30) -> list[str]:
    lines = [f"### Trials that failed with an error ({len(errored)})", "",
             "Counted as not solved above. Rerunning the campaign keeps them (the failure is the trial's "
             "outcome for its seed); a new `--out` folder runs them again.", "",
             "| trial | error | where |", "|---|---|---|"]
    for r in sorted(errored, key=lambda r: (r["problem"], r["algorithm"], r["seed"]))[:most]:
        msg = f"{r.get('error_type') or 'Error'}: {r['error']}".replace("|", "\\|")
        lines.append(f"| {r['key']} | {msg} | {r.get('error_where') or ''} |")
    if len(errored) > most:
        lines.append(f"| ... | {len(errored) - most} more in trials.jsonl | |")
    return lines + [""]


def curves(rs: list[dict[str, Any]], grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(fraction of trials solved, mean fraction of objects at goal) at each time of
    ``grid`` (seconds). A trial's objects-at-goal holds its last traced value after
    planning stopped. Trials that failed with an error count as never solved and are
    left out of objects at goal (NaN if no trial ran)."""
    solved = np.zeros_like(grid)
    at_goal = np.zeros_like(grid)
    ran = [r for r in rs if not failed(r)]
    for r in rs:
        if r["solved"]:
            solved += grid >= r["time_to_solve_s"]
    for r in ran:
        tr = np.asarray(r["trace"], dtype=float).reshape(-1, 4)
        idx = np.searchsorted(tr[:, 0], grid, side="right") - 1
        vals = np.where(idx >= 0, tr[np.clip(idx, 0, None), 2], tr[0, 2])
        at_goal += vals / r["num_objects"]
    return solved / max(1, len(rs)), (at_goal / len(ran) if ran else np.full_like(grid, np.nan))


def plot_curves(problems: list[str], groups, path: Path) -> None:
    """One panel per problem: % solved (solid) and % objects at goal (dotted) over
    time, ILS (blue) against epsilon-greedy (red), as in the paper's Fig. 3."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(problems)
    cols = min(n, 3)
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for ax, p in zip(axes.flat, problems):
        limit = max((r["time_limit_s"] for a in ("ils", "egreedy") for r in groups.get((p, a), [])
                     if r.get("time_limit_s") is not None), default=1.0)
        grid = np.linspace(0.0, limit, 400)
        for a, color in (("ils", "tab:blue"), ("egreedy", "tab:red")):
            rs = groups.get((p, a))
            if not rs:
                continue
            sv, ag = curves(rs, grid)
            ax.plot(grid, 100 * sv, "-", color=color, label=f"{ALGO_LABEL[a]} solved (n={len(rs)})")
            ax.plot(grid, 100 * ag, ":", color=color, label=f"{ALGO_LABEL[a]} objects at goal")
        ax.set_title(p)
        ax.set_xlabel("planning time (s)")
        ax.set_ylabel("%")
        ax.set_ylim(-2, 102)
        ax.set_xlim(0, limit)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes_atomic(buf.getvalue(), path)


def make_report(meta: dict[str, Any], records: list[dict[str, Any]], *, out_path: Path,
                plot_path: Path | None, extra: str | None = None) -> str:
    """The report's Markdown text (and the plot, if ``plot_path``)."""
    groups = _groups(records)
    problems = _problem_order(records)
    m = meta.get("machine", {})
    lines = ["# Benchmark results: Tables II and III reproduced", ""]
    if meta.get("command"):
        lines += ["Campaign command:", "", "```", meta["command"], "```", ""]
    if meta.get("note"):
        lines += [f"Note: {meta['note']}", ""]
    errored = [r for r in records if failed(r)]
    lines += [f"Report: `rearrange report` over {len(records)} trials "
              f"({sum(bool(r['solved']) for r in records)} solved"
              + (f", {len(errored)} failed with an error" if errored else "") + ").", ""]
    if m:
        lines += [f"- Our machine: {m.get('cpu', '?')}, {m.get('cores', '?')} cores, Python {m.get('python', '?')}, "
                  f"{meta.get('executor', '?')} executor with {meta.get('workers', '?')} worker(s) "
                  "(one trial per worker; each trial is single-threaded)."]
    lines += [f"- Paper's machine: {PAPER_MACHINE}."]
    st = meta.get("settings", {})
    if st:
        ov = st.get("planner") or {}
        regions = sorted({str(r.get("params", {}).get("block_region", "not recorded")) for r in records
                          if not failed(r)})
        lines += [f"- Settings: engine `{st.get('engine', 'quasistatic')}`; planner parameters from the problem "
                  f"files (paper section VI-B)" + (f", overridden by `{ov}`" if ov else "") +
                  f"; block region {', '.join(regions) or 'not recorded'}" +
                  (f"; time limit override {st['time_limit_s']} s" if st.get("time_limit_s") else "; the paper's time limits") +
                  (f"; iteration cap {st['max_iterations']}" if st.get("max_iterations") else "") + "."]
    lines += ["- Success = TERMINAL (every object within tolerance) within the time limit. Time to solve is "
              "planning time (kernel load/compile excluded); medians and 90th percentiles count unsolved trials "
              "as never solving ('not solved' when too few were). Intervals are 95% Wilson score intervals; the "
              "paper's ± figures are as printed there (it does not say which interval). A trial that failed with "
              "an error (e.g. its seed's initial state could not be placed) counts as a trial not solved; it is "
              "left out of objects at goal, pushes and rollouts, and listed under 'Trials that failed with an "
              "error'.", ""]
    for a in ("ils", "egreedy"):
        if any(k[1] == a for k in groups):
            lines += _table(a, problems, groups) + [""]
    v = _verdicts(problems, groups)
    if v:
        lines += ["### Against the paper", ""] + v + [""]
    chars = [s for s in (groups.get(("character", a)) for a in ("ils", "egreedy")) if s]
    if chars:
        letters = sorted({r["letter"] for rs in chars for r in rs})
        lines += [f"Character pools the letters {''.join(letters)} (trial N plans letter N mod 26).", ""]
    for a in ("ils", "egreedy"):
        rs = groups.get(("sorting-24", a))
        if rs:
            s = summarize(rs)
            lines.append(f"- Sorting-24 median pushes, {ALGO_LABEL[a]}: {s['median_pushes_solved']:.0f} over solved "
                         f"trials (paper: \"100 to 200 actions\").")
    mem = [(a, summarize(groups[("sorting-100", a)])["peak_rss_mb"]) for a in ("ils", "egreedy")
           if ("sorting-100", a) in groups]
    for a, mb in mem:
        lines.append(f"- Sorting-100, {ALGO_LABEL[a]}: largest worker peak RSS {mb:.0f} MB (a worker's peak over "
                     "all trials it ran, so an upper bound for one trial).")
    lines.append("")
    if errored:
        lines += _failed_section(errored)
    if plot_path is not None:
        plot_curves(problems, groups, plot_path)
        rel = os.path.relpath(plot_path, out_path.parent)
        lines += ["### Solved and objects at goal over time (like the paper's Fig. 2 and 3)", "",
                  f"![solved and objects at goal over time]({rel})", "",
                  "Solid: % of trials solved by time t; dotted: mean % of objects at goal at time t. Blue ILS, "
                  "red ε-greedy.", ""]
    if extra:
        lines += [extra.rstrip(), ""]
    return "\n".join(lines)
