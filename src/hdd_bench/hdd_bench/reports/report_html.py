"""The bench's Markdown as one self-contained HTML page: the campaign report's ``report.html`` and
the population report's ``population.html``.

CommonMark with GFM tables (markdown-it-py), so a cell's ``\\|`` (see :mod:`hdd_common.md_table`)
stays in its cell; a table of contents from the h2/h3 headings; figures inline by their relative
paths; a small inline stylesheet and nothing fetched from the network.
"""
from __future__ import annotations

import html
import re

from markdown_it import MarkdownIt
from markdown_it.token import Token

TOC_LEVELS = ("h2", "h3")

STYLE = """
body{font-family:sans-serif;max-width:72em;margin:1em auto;padding:0 1em;line-height:1.4;color:#222}
table{width:100%;border-collapse:collapse;margin:.5em 0 1em}
th,td{border:1px solid #999;padding:2px 6px;font-size:90%;text-align:left;vertical-align:top;overflow-wrap:break-word}
th{background:#eee}
tbody tr:nth-child(even){background:#f7f7f7}
img{max-width:100%;height:auto;display:block;margin:.5em auto}
code{background:#f2f2f2;padding:0 .2em}
nav.toc{border:1px solid #ccc;background:#fafafa;padding:.3em 1em;margin:1em 0}
nav.toc ul{margin:.2em 0;padding-left:1.5em}
"""


def _parser() -> MarkdownIt:
    # raw HTML off: the report's text comes from run data and must show as written
    return MarkdownIt("commonmark", {"html": False}).enable("table")


def slug(text: str, taken: set[str]) -> str:
    """An id for a heading, unique among ``taken`` (which it joins): lower case, words by ``-``."""
    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
    name, n = base, 1
    while name in taken:
        n += 1
        name = f"{base}-{n}"
    taken.add(name)
    return name


def _plain(inline: Token) -> str:
    """A heading's text as a reader sees it (code spans without their backticks)."""
    return "".join(c.content for c in inline.children or [] if c.type in ("text", "code_inline"))


def anchor_headings(tokens: list[Token]) -> list[tuple[str, str, str]]:
    """Give each h2/h3 heading an ``id``; return them as (tag, id, text) in document order."""
    taken: set[str] = set()
    entries = []
    for i, tok in enumerate(tokens):
        if tok.type == "heading_open" and tok.tag in TOC_LEVELS:
            text = _plain(tokens[i + 1])
            ident = slug(text, taken)
            tok.attrSet("id", ident)
            entries.append((tok.tag, ident, text))
    return entries


def _link(ident: str, text: str) -> str:
    return f"<a href=\"#{ident}\">{html.escape(text)}</a>"


def toc_html(entries: list[tuple[str, str, str]]) -> str:
    """The table of contents: each h2 with its h3 headings nested under it."""
    if not entries:
        return ""
    groups: list[tuple[tuple[str, str] | None, list[tuple[str, str]]]] = []
    for tag, ident, text in entries:
        if tag == "h2" or not groups:
            # an h3 before any h2 hangs under an item of its own
            groups.append(((ident, text) if tag == "h2" else None, []))
        if tag == "h3":
            groups[-1][1].append((ident, text))
    items = []
    for head, subs in groups:
        sub = "<ul>" + "".join(f"<li>{_link(*s)}</li>" for s in subs) + "</ul>" if subs else ""
        items.append(f"<li>{_link(*head) if head else ''}{sub}</li>")
    return "<nav class=\"toc\"><strong>Contents</strong><ul>" + "".join(items) + "</ul></nav>\n"


def render(md: str, title: str) -> str:
    """One HTML page from the bench's Markdown.

    Parameters
    ----------
    md
        The document, CommonMark with GFM tables; image paths relative to where the page is written.
    title
        The page's ``<title>``.

    Returns
    -------
    str
        A UTF-8 HTML document, the table of contents just before the first h2/h3 heading (after the
        title and the opening lines).
    """
    parser = _parser()
    env: dict = {}
    tokens = parser.parse(md, env)
    toc = toc_html(anchor_headings(tokens))
    cut = next((i for i, t in enumerate(tokens) if t.type == "heading_open" and t.tag in TOC_LEVELS), len(tokens))
    head = parser.renderer.render(tokens[:cut], parser.options, env)
    body = parser.renderer.render(tokens[cut:], parser.options, env)
    return ("<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(title)}</title><style>{STYLE}</style></head>\n"
            f"<body>\n{head}{toc}{body}</body></html>\n")
