"""Where results go: one folder per budget, so results of one budget never touch another's.

    results/<budget>/      the default output of every command (git-ignored): reports, figures, runs/, studies/
    reports/<budget>/      committed results (`reduced`, `evidence`), written only by passing --out reports/<budget>
    reports/bench/         the committed speed table (`python -m harness bench --out reports/bench`)

An output folder is stamped with its budget in a file `BUDGET` the first time a command writes there; any
command of another budget pointed at it is refused before any work, so a `ci` run can never overwrite, mix
into or mark as stale the committed `reduced` results, whatever `--out` says.
"""

from __future__ import annotations

import os
from pathlib import Path

from algorithms.config import ConfigError

RESULTS = Path("results")
STAMP = "BUDGET"


def default_out(budget: str) -> Path:
    return RESULTS / budget


def stamped_budget(out: Path) -> str | None:
    path = Path(out) / STAMP
    try:
        return path.read_text().strip() or None
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as e:
        raise ConfigError(f"--out={str(out)!r}: cannot read {path} ({e.strerror})") from None


def check_out(out: Path, budget: str, option: str = "--out") -> None:
    """Refuse, before any work, an output folder that is a file, not writable, or holds another budget's results."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{option}={str(out)!r}: is a file, not a folder; choose a folder (default: {default_out(budget)})")
    parent = next((p for p in (out, *out.parents) if p.exists()), Path("."))
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{option}={str(out)!r}: {parent} is not writable; choose another folder (default: {default_out(budget)})")
    stamped = stamped_budget(out)
    if stamped is not None and stamped != budget:
        raise ConfigError(f"{option}={str(out)!r}: holds results of budget {stamped!r}, not {budget!r}; each budget has its own "
                          f"folder (default: {default_out(budget)})")


def claim_out(out: Path, budget: str, option: str = "--out") -> Path:
    """`check_out`, then create the folder and stamp it with `budget`. Returns the folder."""
    check_out(out, budget, option)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if stamped_budget(out) is None:
            from .io import atomic_write_text

            atomic_write_text(out / STAMP, budget + "\n")
    except OSError as e:
        raise ConfigError(f"{option}={str(out)!r}: cannot write there ({e.strerror}); choose another folder") from None
    return out
