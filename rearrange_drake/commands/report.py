"""``rearrange report``: a Markdown report and plots of a results folder."""

from __future__ import annotations

from pathlib import Path


def register(subs) -> None:
    p = subs.add_parser(
        "report", help="write a Markdown report (Tables II/III, curves) of a bench results folder",
        description="Summarize FOLDER/trials.jsonl like the paper's Tables II and III, with the paper's figures "
                    "beside ours and 95% Wilson intervals, and plot solved / objects at goal over time.")
    p.add_argument("folder", metavar="FOLDER", help="results folder written by `rearrange bench --out`")
    p.add_argument("--out", metavar="REPORT.md", help="report file (default FOLDER/REPORT.md)")
    p.add_argument("--plot", metavar="CURVES.png",
                   help="plot file (default: next to the report, <report name>_curves.png)")
    p.add_argument("--no-plot", action="store_true", help="write no plot")
    p.add_argument("--notes", metavar="NOTES.md", help="Markdown appended to the report verbatim")
    p.set_defaults(func=cmd_report)


def cmd_report(args) -> int:
    from ..bench.report import make_report
    from ..bench.results import load_campaign
    from ..core.errors import InputError
    from ..core.files import write_text_atomic
    from .options import check_writable

    meta, records = load_campaign(args.folder)
    if not records:
        raise InputError(str(Path(args.folder) / "trials.jsonl"), "", "no finished trials to report")
    out = Path(args.out) if args.out else Path(args.folder) / "REPORT.md"
    check_writable(out, "--out")
    plot = None if args.no_plot else (Path(args.plot) if args.plot else out.with_name(out.stem + "_curves.png"))
    if plot is not None:
        check_writable(plot, "--plot")
    extra = None
    if args.notes:
        try:
            extra = Path(args.notes).read_text()
        except OSError as exc:
            raise InputError(args.notes, "", f"cannot read notes: {exc.strerror}") from None
    text = make_report(meta, records, out_path=out, plot_path=plot, extra=extra)
    write_text_atomic(text, out)
    print(f"report: {len(records)} trials -> {out}" + (f" and {plot}" if plot else ""), flush=True)
    return 0
