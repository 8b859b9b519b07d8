"""What every report writes with: one number format and one atomic writer (the figures' writer is `figures.save`)."""

from __future__ import annotations

import math
from pathlib import Path

from ..io import atomic_write_text


def fmt(x: float | None, digits: int = 1) -> str:
    """`x` with `digits` decimals; "n/a" for None, NaN or an infinity (a number that does not exist is never printed as one)."""
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def write(path: Path, parts: list[str]) -> Path:
    """The report's lines, joined, with one trailing newline, written atomically (a reader sees the old report or the new)."""
    atomic_write_text(path, "\n".join(parts).rstrip() + "\n")
    return path
