"""A report's Markdown as one self-contained HTML file that opens in any browser.

``write_html(markdown_path)`` writes ``report.html`` beside ``report.md``: the same text,
tables and lists, and every figure inline, so the file needs no server, no network and
no folder beside it.  A figure saved with its SVG twin (``traces.files.save_figure(...,
svg=True)``) goes in as inline SVG, vector and zoomable in the browser; one without a twin
as its PNG, base64-encoded.

The Markdown is the reports' own small subset: ``#`` headings, paragraphs, ``-`` lists,
pipe tables, ``![alt](file)`` figures on their own line, fenced code, and inline
``code``, ``**bold**`` and ``[text](link)``.
"""
import base64
import html
import re
from pathlib import Path

from traces.files import atomic_output

_STYLE = """body{font-family:system-ui,sans-serif;max-width:70em;margin:2em auto;padding:0 1em;
line-height:1.45;color:#222}table{border-collapse:collapse;margin:1em 0}
td,th{border:1px solid #bbb;padding:.25em .5em;vertical-align:top}th{background:#eee}
figure{margin:1.5em 0}figure svg,figure img{max-width:100%;height:auto}
code{background:#f3f3f3;padding:0 .2em}pre{background:#f3f3f3;padding:.6em;overflow:auto}"""
_IMAGE = re.compile(r"^!\[(?P<alt>[^\]]*)\]\((?P<file>[^)]+)\)$")


def write_html(markdown_path):
    """Write ``report.html`` beside ``markdown_path``; returns its path."""
    markdown_path = Path(markdown_path)
    text = markdown_path.read_text()
    title = next((_plain(line[2:]) for line in _outside_fences(text.splitlines())
                  if line.startswith("# ")), "Report")
    body = "\n".join(_blocks(text.splitlines(), markdown_path.parent))
    page = (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>\n"
            f"<body>\n{body}\n</body></html>\n")
    path = markdown_path.with_suffix(".html")
    with atomic_output(path) as tmp:
        tmp.write_text(page)
    return path


def _blocks(lines, folder):
    """The HTML of each block of the Markdown ``lines``."""
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
        elif line.startswith("```"):
            end = next((j for j in range(i + 1, len(lines)) if lines[j].startswith("```")),
                       len(lines))
            yield "<pre><code>" + html.escape("\n".join(lines[i + 1:end])) + "</code></pre>"
            i = end + 1
        elif line.startswith("#"):
            marks = len(line) - len(line.lstrip("#"))
            level = min(marks, 6)  # HTML has six heading levels
            yield f"<h{level}>{_inline(line[marks:].strip())}</h{level}>"
            i += 1
        elif _IMAGE.match(line.strip()):
            yield _figure(_IMAGE.match(line.strip()), folder)
            i += 1
        elif line.startswith("|"):
            j = _run(lines, i, lambda x: x.startswith("|"))
            yield _table(lines[i:j])
            i = j
        elif line.startswith("- "):
            j = _run(lines, i, lambda x: x.startswith("- ") or x.startswith("  "))
            yield _list(lines[i:j])
            i = j
        else:
            j = _run(lines, i, lambda x: x.strip() and not x.startswith(("#", "|", "- ", "```"))
                     and not _IMAGE.match(x.strip()))
            yield "<p>" + _inline(" ".join(x.strip() for x in lines[i:j])) + "</p>"
            i = j


def _run(lines, start, belongs):
    """The end of the run of lines from ``start`` that ``belongs`` accepts."""
    end = start + 1
    while end < len(lines) and belongs(lines[end]):
        end += 1
    return end


def _outside_fences(lines):
    """The lines that are not inside a fenced code block."""
    inside = False
    for line in lines:
        if line.startswith("```"):
            inside = not inside
        elif not inside:
            yield line


def _plain(text):
    """Inline Markdown as plain text (a page title)."""
    return re.sub(r"[`*]", "", text).strip()


def _cells(row):
    """A table row's cells, a | inside `code` no separator."""
    cells, current, code = [], "", False
    for char in row.strip().strip("|"):
        if char == "`":
            code = not code
        if char == "|" and not code:
            cells.append(current.strip())
            current = ""
        else:
            current += char
    return cells + [current.strip()]


def _table(rows):
    cells = [_cells(row) for row in rows]
    body = [r for r in cells[1:] if not all(re.fullmatch(r":?-+:?", c) for c in r)]
    head = "".join(f"<th>{_inline(c)}</th>" for c in cells[0])
    rows_html = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>"
                        for r in body)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{rows_html}</tbody></table>"


def _list(lines):
    items, current = [], None
    for line in lines:
        if line.startswith("- "):
            current = [line[2:]]
            items.append(current)
        else:
            current.append(line.strip())
    return "<ul>" + "".join(f"<li>{_inline(' '.join(item))}</li>" for item in items) + "</ul>"


def _figure(match, folder):
    """A figure inline: its SVG twin, else its PNG as a data URI."""
    file = folder / match["file"]
    alt = html.escape(match["alt"])
    svg = file.with_suffix(".svg")
    if svg.is_file():
        content = svg.read_text()
        content = content[content.index("<svg"):]  # no XML declaration or doctype inside HTML
        return f"<figure>{content}<figcaption>{alt}</figcaption></figure>"
    if not file.is_file():
        return f"<p><em>(figure {alt}: {html.escape(match['file'])} is missing)</em></p>"
    data = base64.b64encode(file.read_bytes()).decode()
    return (f"<figure><img alt=\"{alt}\" src=\"data:image/png;base64,{data}\">"
            f"<figcaption>{alt}</figcaption></figure>")


def _inline(text):
    """Escaped text with Markdown's inline code, bold and links."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if part.startswith("`") and part.endswith("`") and len(part) > 1:
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
            continue
        part = html.escape(part)
        part = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", part)
        part = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', part)
        out.append(part)
    return "".join(out)
