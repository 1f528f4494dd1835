"""The writer of reports/benchmarks.md that `make bench` and the study scripts share: one marked section per
benchmark, replaced in place."""

from __future__ import annotations

import datetime
import os
import platform
import re
from pathlib import Path

from graspeval.files import atomic_write_text
from graspeval.paths import REPO_ROOT

__all__ = ["REPORT_PATH", "machine_description", "write_section"]

REPORT_PATH = REPO_ROOT / "reports" / "benchmarks.md"  # in a checkout
_HEADER = "# Benchmarks\n\nWritten by `make bench`; each section is replaced when its benchmark runs again.\n"


def machine_description() -> str:
    """One line: date, nproc, CPU model, Python."""
    model = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    today = datetime.date.today().isoformat()
    return f"{today}; {os.cpu_count()} CPUs (nproc), {model}; Python {platform.python_version()}"


def write_section(title: str, markdown: str, path: Path = REPORT_PATH) -> None:
    """Replace (or append) the section between ``<!-- begin: title -->`` and ``<!-- end: title -->``.

    Args:
        title: section name, also its marker.
        markdown: the section body (a heading is added from ``title``).
        path: the report file, created with a short header when missing.
    """
    begin, end = f"<!-- begin: {title} -->", f"<!-- end: {title} -->"
    block = f"{begin}\n## {title}\n\n{markdown.strip()}\n{end}"
    text = path.read_text() if path.exists() else _HEADER
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if pattern.search(text):
        text = pattern.sub(lambda _: block, text)
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    atomic_write_text(path, text)
