"""What the `uvmodel` command modules share: the error console and the one way a command refuses its input."""

from __future__ import annotations

import typer
from rich.console import Console

__all__ = ["USAGE_ERROR", "err", "fail"]

USAGE_ERROR = 2
err = Console(stderr=True, soft_wrap=True)


def fail(message: str) -> None:
    """Print ``error: message`` on stderr and exit with status 2 (a user's mistake, no traceback)."""
    err.print(f"[bold red]error:[/] {message}", highlight=False)
    raise typer.Exit(USAGE_ERROR)
