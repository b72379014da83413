"""The report's document: blocks rendered to Markdown and HTML, and the small formatting helpers
every section of :mod:`gazelayer.evaluate.report` uses."""

from __future__ import annotations

import html

from gazelayer.evaluate import convergence

__all__ = ["Doc", "md_table", "value_text", "convergence_text", "not_converged"]


class Doc:
    """Blocks rendered to Markdown and to HTML."""

    def __init__(self) -> None:
        self.blocks: list[tuple] = []

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def table(self, md: str) -> None:
        self.blocks.append(("table", md))

    def img(self, name: str, caption: str) -> None:
        self.blocks.append(("img", name, caption))

    def markdown(self) -> str:
        out = []
        for b in self.blocks:
            if b[0] == "h":
                out.append("#" * b[1] + " " + b[2])
            elif b[0] == "p":
                out.append(b[1])
            elif b[0] == "table":
                out.append(b[1])
            else:
                out.append(f"![{b[2]}]({b[1]})\n\n*{b[2]}*")
        return "\n\n".join(out) + "\n"

    def html(self, title: str) -> str:
        out = [
            f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
            "<style>body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}"
            "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}"
            "img{max-width:100%}figcaption{font-style:italic;font-size:13px}</style></head><body>",
        ]
        for b in self.blocks:
            if b[0] == "h":
                out.append(f"<h{b[1]}>{html.escape(b[2])}</h{b[1]}>")
            elif b[0] == "p":
                out.append(f"<p>{html.escape(b[1])}</p>")
            elif b[0] == "table":
                rows = [r for r in b[1].strip().splitlines() if not set(r) <= set("|-: ")]
                cells = [[html.escape(c.strip()) for c in r.strip().strip("|").split("|")] for r in rows]
                body = "".join(
                    "<tr>"
                    + "".join(f"<{'th' if i == 0 else 'td'}>{c}</{'th' if i == 0 else 'td'}>" for c in row)
                    + "</tr>"
                    for i, row in enumerate(cells)
                )
                out.append(f"<table>{body}</table>")
            else:
                out.append(
                    f"<figure><img src='{html.escape(b[1])}'><figcaption>{html.escape(b[2])}</figcaption></figure>"
                )
        out.append("</body></html>")
        return "\n".join(out)


def md_table(head: list[str], rows: list[list]) -> str:
    """A Markdown table of ``head`` and ``rows`` (each cell through ``str``)."""
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def value_text(v, fmt: str = "{:.3f}", unit: str = "") -> str:
    """``v`` formatted with ``fmt`` and ``unit``; an en dash for ``None``."""
    return "–" if v is None else fmt.format(v) + unit


def convergence_text(block: dict, what: str) -> str:
    """A sentence on a study's ``"convergence"`` block (:func:`gazelayer.evaluate.convergence.sentence`)."""
    return convergence.sentence(block, what)


def not_converged(res: dict, verdict: str) -> str:
    """A summary row's verdict, prefixed by the study's "NOT CONVERGED" verdict when it has one."""
    return f"{res['verdict']}; {verdict}" if res.get("verdict") else verdict
