"""The command lines' one parser: tyro over a dataclass, its errors as one line."""

from __future__ import annotations

import contextlib
import io

import tyro


class CommandLineError(ValueError):
    """A flag or value the command line cannot take; its message is one line."""


def one_line(boxed: str, prog: str) -> str:
    """tyro's parse error (in a box, or plain where stderr is no terminal) as one line: its message, and the flags
    it suggests."""
    rows = [r.strip().strip("│|┃").strip() for r in boxed.strip().splitlines()[1:]]  # the first is the box's title
    sections = [[]]
    for row in rows:
        if any(c.isalnum() for c in row):
            sections[-1].append(row)
        else:  # a rule between sections, or the bottom border
            sections.append([])
    sections = [part for part in sections if part]
    message = " ".join(sections[0]) if sections else "could not parse the command line"
    suggested = [r.split()[0] for part in sections[1:] if part[0].startswith("Perhaps")
                 for r in part[1:] if r.startswith("--")]
    if suggested:
        message += f"; perhaps you meant {', '.join(suggested)}"
    return f"{message} ({prog} --help lists every flag)"


def parse(cls, argv: list[str], prog: str, description: str, default=None):
    """tyro.cli(cls) over argv (--help prints and exits 0); a parse error raises CommandLineError."""
    errors = io.StringIO()
    try:
        with contextlib.redirect_stderr(errors):
            return tyro.cli(cls, default=default, args=argv, prog=prog, description=description)
    except SystemExit as e:
        if e.code:
            raise CommandLineError(one_line(errors.getvalue(), prog)) from None
        raise
