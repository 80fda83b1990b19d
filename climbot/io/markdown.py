"""Markdown tables: the one place every report's table is rendered, its cells escaped."""

from __future__ import annotations


def value_text(value) -> str:
    """A sweep axis' value as text: a number by :g, a name (a controller's) as it is."""
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


def cell(value) -> str:
    """One table cell: a `|` is escaped (`\\|`, which would otherwise end the cell), a
    newline becomes a space, and None an empty cell."""
    if value is None:
        return ""
    text = str(value).replace("\r\n", " ").replace("\n", " ").replace("\r", " ")
    return text.replace("\\|", "|").replace("|", "\\|")


def markdown_table(headers, rows) -> str:
    """A GitHub markdown table of `headers` and `rows` (each as many cells as headers),
    every cell escaped (`cell`); its lines joined by newlines, none after the last.

    Raises:
        ValueError: a row with another number of cells than the header.
    """
    headers = list(headers)
    lines = ["| " + " | ".join(cell(h) for h in headers) + " |",
             "|" + "---|" * len(headers)]
    for row in rows:
        row = list(row)
        if len(row) != len(headers):
            raise ValueError(f"a table row has {len(row)} cells for {len(headers)} columns: "
                             f"{row!r}")
        lines.append("| " + " | ".join(cell(v) for v in row) + " |")
    return "\n".join(lines)


def table_columns(line: str) -> int:
    """How many cells a markdown table line has (an escaped `\\|` is inside a cell)."""
    body = line.strip()
    if not (body.startswith("|") and body.endswith("|")):
        raise ValueError(f"not a table line: {line!r}")
    cells, k, depth = 1, 1, len(body) - 1
    while k < depth:
        if body[k] == "\\":
            k += 2
            continue
        if body[k] == "|":
            cells += 1
        k += 1
    return cells


def tables(text: str) -> list[list[str]]:
    """The markdown tables of `text`: each a list of its lines (header, rule, rows)."""
    found, current = [], []
    for line in text.splitlines():
        if line.strip().startswith("|"):
            current.append(line)
        elif current:
            found.append(current)
            current = []
    if current:
        found.append(current)
    return found
