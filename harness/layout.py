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
import re
from pathlib import Path

from algorithms.config import ConfigError

RESULTS = Path("results")
STAMP = "BUDGET"


def default_out(budget: str) -> Path:
    return RESULTS / budget


def stamped_budget(out: Path, option: str = "--out") -> str | None:
    """The budget `out` is stamped with; None when it has no stamp. A stamp that is there but empty, not text, or not a
    budget's name is refused: counting it as unstamped would let any budget write into the folder."""
    path = Path(out) / STAMP
    try:
        raw = path.read_bytes()
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as e:
        raise ConfigError(f"{option}={str(out)!r}: cannot read {path} ({e.strerror})") from None
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        text = None
    if not text or not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", text):
        what = "empty" if text == "" else "not text" if text is None else f"not a budget's name ({text[:40]!r})"
        raise ConfigError(f"{option}={str(out)!r}: its budget stamp {path} is {what}; fix it (write the budget of the results there, "
                          f"e.g. 'ci') or remove it")
    return text


def _short(path: Path) -> str:
    text = str(path)
    return text if len(text) <= 80 else text[:60] + "..." + text[-17:]


def _limits(folder: Path) -> tuple[int, int]:
    try:
        return os.pathconf(folder, "PC_NAME_MAX"), os.pathconf(folder, "PC_PATH_MAX")
    except (OSError, ValueError):
        return 255, 4096


def check_path(path: Path, option: str) -> None:
    """Refuse, before any work, a path that cannot become a folder: a name longer than the file system allows
    (ENAMETOOLONG), a dangling symlink on the way, or a file where a folder must go."""
    path = Path(path)
    folder = Path(path.anchor or ".")  # the deepest existing folder so far, from the top down
    for p in (*reversed(path.parents), path):
        if p == folder or str(p) in ("", "."):
            continue
        name_max, path_max = _limits(folder)
        if len(os.fsencode(p.name)) > name_max:
            raise ConfigError(f"{option}={_short(path)!r}: a folder name of {len(os.fsencode(p.name))} bytes is longer than this file "
                              f"system allows ({name_max}); choose shorter names")
        if p.is_symlink() and not p.exists():
            raise ConfigError(f"{option}={_short(path)!r}: {_short(p)} is a dangling symlink (to {os.readlink(p)!r}); remove it or point it "
                              "at a folder")
        if p.exists() and not p.is_dir():
            if p != path:
                raise ConfigError(f"{option}={_short(path)!r}: {_short(p)} is a file, not a folder; choose a path of folders")
            return
        if p.is_dir():
            folder = p
    if len(os.fsencode(os.path.abspath(path))) >= _limits(folder)[1]:
        raise ConfigError(f"{option}={_short(path)!r}: the path is longer than this file system allows ({_limits(folder)[1]} bytes); "
                          "choose a shorter one")


def check_out(out: Path, budget: str, option: str = "--out") -> None:
    """Refuse, before any work, an output folder that is a file, not writable, or holds another budget's results."""
    out = Path(out)
    check_path(out, option)  # first: a name too long for the file system makes even `exists` fail
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{option}={str(out)!r}: is a file, not a folder; choose a folder (default: {default_out(budget)})")
    parent = next((p for p in (out, *out.parents) if p.exists()), Path("."))
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{option}={str(out)!r}: {parent} is not writable; choose another folder (default: {default_out(budget)})")
    stamped = stamped_budget(out, option)
    if stamped is not None and stamped != budget:
        raise ConfigError(f"{option}={str(out)!r}: holds results of budget {stamped!r}, not {budget!r}; each budget has its own "
                          f"folder (default: {default_out(budget)})")


def claim_out(out: Path, budget: str, option: str = "--out") -> Path:
    """`check_out`, then create the folder and stamp it with `budget`. Returns the folder."""
    check_out(out, budget, option)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if stamped_budget(out, option) is None:
            from .io import atomic_write_text

            atomic_write_text(out / STAMP, budget + "\n")
    except OSError as e:
        raise ConfigError(f"{option}={str(out)!r}: cannot write there ({e.strerror}); choose another folder") from None
    return out
