"""Plain tables rendered as Markdown, LaTeX or aligned terminal text.

A :class:`Table` is a title, column headers and rows of already-formatted cells; ``groups``
(row counts) mark horizontal rules between blocks of rows (LaTeX ``\\hline``; a blank
separator in terminal text), as the paper separates its 80 m and 50 m blocks.
Headers may hold LaTeX in ``latex_headers``; cells are escaped for LaTeX unless they are
marked as math with :class:`Math`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Math", "Table", "to_markdown", "to_latex", "to_text", "latex_escape"]

_LATEX_SPECIALS = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


class Math(str):
    """A cell whose Markdown text is ``plain`` and whose LaTeX is given verbatim."""

    def __new__(cls, plain: str, latex: str):
        obj = super().__new__(cls, plain)
        obj.latex = latex
        return obj


def latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIALS.get(c, c) for c in text)


@dataclass
class Table:
    title: str
    headers: list[str]
    rows: list[list[str]]
    latex_headers: list[str] | None = None
    groups: list[int] = field(default_factory=list)  # sizes of row blocks; [] = one block
    label: str | None = None  # LaTeX \label

    def blocks(self) -> list[list[list[str]]]:
        if not self.groups:
            return [self.rows]
        out, start = [], 0
        for size in self.groups:
            out.append(self.rows[start : start + size])
            start += size
        return [b for b in out if b]


def _md_cell(cell: str) -> str:
    return str(cell).replace("|", "\\|")


def to_markdown(table: Table) -> str:
    lines = [f"**{table.title}**", ""]
    lines.append("| " + " | ".join(_md_cell(h) for h in table.headers) + " |")
    lines.append("|" + "|".join([":---"] + ["---:"] * (len(table.headers) - 1)) + "|")
    for row in table.rows:
        lines.append("| " + " | ".join(_md_cell(c) for c in row) + " |")
    return "\n".join(lines) + "\n"


def _latex_cell(cell: str) -> str:
    return cell.latex if isinstance(cell, Math) else latex_escape(str(cell))


def to_latex(table: Table) -> str:
    headers = table.latex_headers or [latex_escape(h) for h in table.headers]
    spec = "|l|" + "c|" * (len(headers) - 1)
    lines = [
        r"\begin{table*}",
        r"\footnotesize",
        r"\begin{center}",
        rf"\begin{{tabular}}{{{spec}}}",
        r"\hline",
        " & ".join(headers) + r" \\",
        r"\hline",
    ]
    for block in table.blocks():
        for row in block:
            lines.append(" & ".join(_latex_cell(c) for c in row) + r" \\")
        lines.append(r"\hline")
    lines += [r"\end{tabular}", r"\end{center}", rf"\caption{{{latex_escape(table.title)}}}"]
    if table.label:
        lines.append(rf"\label{{{table.label}}}")
    lines.append(r"\end{table*}")
    return "\n".join(lines) + "\n"


def to_text(table: Table) -> str:
    """Aligned columns for the terminal."""
    cells = [table.headers] + [[str(c) for c in r] for r in table.rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(table.headers))]

    def fmt(row: list[str]) -> str:
        return "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths)))

    rule = "-" * len(fmt(table.headers))
    lines = [table.title, rule, fmt(table.headers), rule]
    for block in table.blocks():
        lines += [fmt([str(c) for c in r]) for r in block]
        lines.append(rule)
    return "\n".join(lines) + "\n"
