"""The shipped problem library as a table (for ``rearrange problems``)."""

from __future__ import annotations

from typing import Any

from .problem_file import library_names, load_problem

COLUMNS = ("name", "num_blocks", "packing_factor", "num_classes", "units", "description")
HEADINGS = {"name": "name", "num_blocks": "blocks", "packing_factor": "pf", "num_classes": "classes",
            "units": "units", "description": "description"}


def library_table() -> list[dict[str, Any]]:
    """One row per library problem, sorted by name.

    Keys: ``name``, ``num_blocks``, ``packing_factor`` (total block area / inner area,
    rounded to 2 places), ``num_classes`` (distinct block classes), ``units`` (the
    length unit) and ``description``. Raises ProblemError if a library file is invalid.
    """
    rows = []
    for name in library_names():
        p = load_problem(name)
        rows.append({
            "name": p.name,
            "num_blocks": p.num_blocks,
            "packing_factor": round(p.packing_factor, 2),
            "num_classes": len({b.cls for b in p.blocks}),
            "units": p.units.length,
            "description": p.description,
        })
    return rows


def format_library_table(rows: list[dict[str, Any]]) -> str:
    """The rows as an aligned text table with a heading line; numbers right-aligned."""
    def cell(key: str, v: Any) -> str:
        return f"{v:.2f}" if key == "packing_factor" else str(v)

    cells = [[HEADINGS[k] for k in COLUMNS]] + [[cell(k, r.get(k, "")) for k in COLUMNS] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(COLUMNS))]
    numeric = {"num_blocks", "packing_factor", "num_classes"}
    lines = []
    for row in cells:
        parts = [v.rjust(w) if k in numeric else v.ljust(w) for k, v, w in zip(COLUMNS, row, widths)]
        lines.append("  ".join(parts).rstrip())
    return "\n".join(lines)
