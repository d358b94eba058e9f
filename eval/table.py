"""A rich table of a :func:`eval.metrics.summarise` result: one row per case and an ``overall`` row.

The overall success rate is the A² split score (mean over cases of per-case success rates); its
interval is the Wilson interval on pooled episodes. Plain text renders fine without a TTY (CI logs).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from rich import box
from rich.console import Console
from rich.table import Table

__all__ = ["fmt_num", "fmt_pct", "fmt_rate_ci", "markdown_table", "print_results", "results_table"]


def fmt_pct(x: float | None) -> str:
    """``0.867`` → ``"86.7%"``; ``"-"`` when undefined."""
    return "-" if x is None else f"{100.0 * x:.1f}%"


def fmt_rate_ci(rate: float | None, ci: Any) -> str:
    """``"86.7% [62.1, 96.3]"``; ``"-"`` when the rate is undefined."""
    if rate is None:
        return "-"
    lo, hi = ci
    return f"{100.0 * rate:.1f}% [{100.0 * lo:.1f}, {100.0 * hi:.1f}]"


def fmt_num(x: float | None, digits: int = 2) -> str:
    """A number with ``digits`` decimals; ``"-"`` when undefined."""
    return "-" if x is None else f"{x:.{digits}f}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]], align: Sequence[str] | None = None) -> str:
    """A Markdown table (``|`` in cells escaped); ``align`` per column: "left" (default) or "right"."""
    marks = ["---:" if a == "right" else "---" for a in (align or ["left"] * len(header))]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(marks) + "|"]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _row(name: str, m: Mapping[str, Any]) -> list[str]:
    return [
        name,
        str(m.get("episodes", 0)),
        fmt_rate_ci(m.get("success_rate"), m.get("success_ci95", (0.0, 1.0))),
        fmt_num(m.get("planning_steps_success")),
        fmt_num(m.get("planning_steps_all")),
        fmt_pct(m.get("grasp_success_rate")),
        fmt_pct(m.get("declutter_rate")),
        fmt_num(m.get("wall_time_s"), 1),
    ]


def results_table(summary: Mapping[str, Any], title: str) -> Table:
    """Build the table: per-case rows (ordered as in ``summary["cases"]``) and an ``overall`` row."""
    table = Table(title=title, box=box.SIMPLE_HEAVY, show_footer=False)
    table.add_column("case", no_wrap=True)
    table.add_column("episodes", justify="right")
    table.add_column("success [95% CI]", justify="right", no_wrap=True)
    table.add_column("steps (successful)", justify="right")
    table.add_column("steps (all)", justify="right")
    table.add_column("grasp success", justify="right")
    table.add_column("declutter", justify="right")
    table.add_column("wall time (s)", justify="right")
    cases = summary.get("cases", {}) or {}
    for case_id, m in cases.items():
        table.add_row(*_row(str(case_id), m))
    if cases:
        table.add_section()
    table.add_row(*_row("overall", summary), style="bold")
    return table


def wide_console(min_width: int) -> Console:
    """A console; off a terminal (CI logs, pipes) at least ``min_width`` columns, where rich would
    default to 80 and squeeze the tables."""
    console = Console()
    return console if console.is_terminal else Console(width=max(console.width, min_width))


def print_results(summary: Mapping[str, Any], title: str, console: Console | None = None) -> None:
    """Print :func:`results_table` to ``console`` (a fresh one, wide enough for CI logs, if None)."""
    console = console or wide_console(140)
    console.print(results_table(summary, title))
    console.print(
        "success = mean over cases of per-case success rate (A² split score); 95% CI = Wilson on pooled "
        "episodes; steps = grasp attempts, mean over successful / all episodes.",
        style="dim",
        soft_wrap=True,
    )


TASK_ORDER = ("pick", "place", "pickplace")
TASK_NAMES = {"pick": "pick", "place": "place", "pickplace": "pick-n-place"}


def table4_cell(summary: Mapping[str, Any] | None, with_ci: bool = False) -> str:
    """A² Table-4 cell: ``"success% / planning steps"`` (place: success only; steps over successes)."""
    if summary is None:
        return ""
    rate = summary.get("success_rate")
    text = fmt_rate_ci(rate, summary.get("success_ci95", (0.0, 1.0))) if with_ci else fmt_pct(rate)
    if summary.get("task") != "place":
        text += f" / {fmt_num(summary.get('planning_steps_success'))}"
    return text


def table4_columns(summaries: list[Mapping[str, Any]]) -> tuple[str, ...]:
    """The columns: task, policy, proposer, seen, unseen, and val / val-novel when such a result is among
    ``summaries``."""
    extra = tuple(sp for sp in ("val", "val-novel") if any(s.get("split") == sp for s in summaries))
    return (*TABLE4_COLUMNS, *extra)


def table4_rows(summaries: list[Mapping[str, Any]], with_ci: bool = False) -> list[list[str]]:
    """Rows [task, policy, proposer, seen cell, unseen cell (, val, val-novel cells)] of the A² Table-4 layout, in
    table order (columns: :func:`table4_columns`).

    Raises:
        ValueError: two summaries for the same task / policy / proposer / split (ambiguous cell).
    """
    cells: dict[tuple[str, str, str], dict[str, Mapping[str, Any]]] = {}
    for s in summaries:
        row = (str(s.get("task")), str(s.get("policy")), str(s.get("proposer")))
        split = str(s.get("split"))
        if split in cells.setdefault(row, {}):
            raise ValueError(f"two result dirs for {row} / {split}; pass one per cell")
        cells[row][split] = s
    order = {t: k for k, t in enumerate(TASK_ORDER)}
    rows = []
    for (task, policy, proposer) in sorted(cells, key=lambda r: (order.get(r[0], 99), r[1], r[2])):
        c = cells[(task, policy, proposer)]
        # a place episode starts with the object in the hand: no grasp proposer plays a part
        shown = "place candidates" if task == "place" else proposer
        splits = table4_columns(summaries)[3:]
        rows.append([TASK_NAMES.get(task, task), policy, shown, *(table4_cell(c.get(sp), with_ci) for sp in splits)])
    return rows


TABLE4_TITLE = "A² Table 4 layout: success / planning steps (mean over successful episodes)"
TABLE4_COLUMNS = ("task", "policy", "proposer", "seen", "unseen")


def table4(summaries: list[Mapping[str, Any]], with_ci: bool = False) -> Table:
    """The A² Table-4 layout (:func:`table4_rows`) as a rich table."""
    table = Table(title=TABLE4_TITLE, box=box.SIMPLE_HEAVY)
    for name in table4_columns(summaries):
        table.add_column(name, justify="left" if name in ("task", "policy", "proposer") else "right", no_wrap=True)
    for row in table4_rows(summaries, with_ci):
        table.add_row(*row)
    return table


def outcome_rows(summaries: list[Mapping[str, Any]]) -> list[list[str]]:
    """Per pick-n-place cell: [policy, proposer, split, episodes, count of each of
    :data:`eval.metrics.PICKPLACE_OUTCOMES`] — where the headline task's episodes were lost."""
    from eval.metrics import PICKPLACE_OUTCOMES

    return [[str(s.get("policy")), str(s.get("proposer")), str(s.get("split")), str(s.get("episodes", 0)),
             *(str(s["outcome_counts"].get(k, 0)) for k in PICKPLACE_OUTCOMES)]
            for s in summaries if s.get("outcome_counts")]


def outcome_markdown(summaries: list[Mapping[str, Any]]) -> str:
    """:func:`outcome_rows` as a Markdown table ("" when no pick-n-place cell is among ``summaries``)."""
    from eval.metrics import PICKPLACE_OUTCOMES

    rows = outcome_rows(summaries)
    if not rows:
        return ""
    header = ["pick-n-place", "proposer", "split", "episodes", *PICKPLACE_OUTCOMES]
    return markdown_table(header, rows, ["left"] * 3 + ["right"] * (len(header) - 3)) + "\n"


def print_table4(summaries: list[Mapping[str, Any]], with_ci: bool = False, console: Console | None = None,
                 allow_mixed: bool = False) -> None:
    """Print :func:`table4`, the pick-n-place outcomes (:func:`outcome_rows`) and the code of the cells
    (:func:`provenance_lines`) to ``console`` (a fresh one, wide enough for CI logs, if None). Cells of
    different code raise ValueError unless ``allow_mixed``."""
    from eval.metrics import PICKPLACE_OUTCOMES

    lines = provenance_lines(summaries, allow_mixed)
    console = console or wide_console(120)
    console.print(table4(summaries, with_ci))
    rows = outcome_rows(summaries)
    if rows:
        t = Table(title="pick-n-place: how the episodes ended", box=box.SIMPLE_HEAVY)
        for name in ("policy", "proposer", "split", "episodes", *PICKPLACE_OUTCOMES):
            t.add_column(name, justify="left" if name in ("policy", "proposer", "split") else "right")
        for row in rows:
            t.add_row(*row)
        console.print(t)
    for line in lines:
        console.print(line, style="bold red" if line.startswith("WARNING") else "dim", soft_wrap=True)


def _cell_name(s: Mapping[str, Any]) -> str:
    return f"{s.get('task')}/{s.get('split')}/{s.get('policy')}/{s.get('proposer')}"


def provenance_lines(summaries: list[Mapping[str, Any]], allow_mixed: bool = False) -> list[str]:
    """Which code produced the cells: one line when every cell comes from one version of the code
    (the same code hash, :mod:`eval.provenance`), else a line per version listing its cells.

    Raises:
        ValueError: cells from different code (or without provenance) and not ``allow_mixed``; the
            message lists them.
    """
    from eval.provenance import describe_code

    groups: dict[str | None, list[Mapping[str, Any]]] = {}
    for s in summaries:
        code = (s.get("provenance") or {}).get("code") or {}
        groups.setdefault(code.get("code_sha256"), []).append(s)
    def commits(members: list[Mapping[str, Any]]) -> str:
        seen = sorted({describe_code((m.get("provenance") or {}).get("code")) for m in members})
        return "; ".join(seen)
    if len(groups) == 1:
        return [f"code of all {len(summaries)} cells: {commits(summaries)}"]
    listing = [f"  {commits(members)}: {', '.join(_cell_name(m) for m in members)}" for members in groups.values()]
    if not allow_mixed:
        raise ValueError(f"the cells come from {len(groups)} different versions of the code, so they do not make "
                         "one table:\n" + "\n".join(listing) + "\nre-run the odd cells at one commit, or pass "
                         "--allow-mixed to print the table marked as mixed")
    return [f"WARNING: mixed table — its cells come from {len(groups)} different versions of the code:", *listing]


def table4_markdown(summaries: list[Mapping[str, Any]], with_ci: bool = False) -> str:
    """The A² Table-4 layout (:func:`table4_rows`) as a Markdown table."""
    columns = table4_columns(summaries)
    align = ["left"] * 3 + ["right"] * (len(columns) - 3)
    outcomes = outcome_markdown(summaries)
    return markdown_table(columns, table4_rows(summaries, with_ci), align) + "\n" + (f"\n{outcomes}" if outcomes else "")
