"""Rows of the Markdown tables the bench writes (the campaign and population reports, the README's
generated tables), every cell through :func:`cell`.

A cell often holds a formula with a literal ``|`` (``|S| l_h/w^2``, ``|1+L_fb|/|1+L_dob|``), which
GFM would take for a column border: escaped as ``\\|`` it stays in its cell, and GitHub and the
report's renderer both show it as a plain ``|``.
"""
from __future__ import annotations


def cell(value) -> str:
    """The Markdown text of one table cell.

    Parameters
    ----------
    value
        Anything with a ``str``: a number, a run id, a formula.

    Returns
    -------
    str
        ``str(value)`` with each ``|`` escaped as ``\\|`` (GFM) and line breaks made spaces, since a
        table row is one line of the source.
    """
    return " ".join(str(value).splitlines()).replace("|", "\\|")


def row(*cells) -> str:
    """One table row, ``| a | b | ... |``, each cell escaped by :func:`cell`."""
    return "| " + " | ".join(cell(c) for c in cells) + " |"


def header(*names) -> list[str]:
    """The header row of a table and the delimiter row under it."""
    return [row(*names), "|" + "---|" * len(names)]
