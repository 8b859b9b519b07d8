"""The one writer of reports: every path checked before any is written, then the files, then the markdown last (a reader
who sees the new report sees its figures too). Each file is written atomically."""

from __future__ import annotations

from pathlib import Path

from algorithms.config import ConfigError

from ..io import atomic_write_text
from .spec import Rendered


def targets(output: str, rendered: Rendered) -> list[str]:
    """Every path (relative to the output folder) a rendered report writes: its files, then `<output>.md`."""
    return [*rendered.files, f"{output}.md"]


def check_paths(out: Path, paths: list[str], option: str = "--out") -> None:
    """Refuse, before anything is written, a path whose place holds a folder, or whose folder is a file."""
    for rel in paths:
        path = Path(out) / rel
        if path.is_dir():
            raise ConfigError(f"{option}={str(out)!r}: {path} is a folder, where the report writes a file; move it aside or choose another --out")
        for parent in path.relative_to(out).parents:
            place = Path(out) / parent
            if str(parent) != "." and place.exists() and not place.is_dir():
                raise ConfigError(f"{option}={str(out)!r}: {place} is a file, where the report writes a folder; move it aside or choose another --out")


def check_outputs(out: Path, output: str) -> None:
    """Before any work: the report's markdown path is not a folder, and `figures/` is not a file."""
    check_paths(out, [f"{output}.md"])
    figures = Path(out) / "figures"
    if figures.exists() and not figures.is_dir():
        raise ConfigError(f"--out={str(out)!r}: {figures} is a file, where the reports write a folder; move it aside or choose another --out")


def _write_file(path: Path, content) -> None:
    if isinstance(content, str):
        atomic_write_text(path, content)
    else:
        from .figures import save

        save(content, path)


def write(out: Path, reports: list[tuple[str, Rendered]]) -> list[Path]:
    """Write every report (`(output name, rendered)`), after checking every path of all of them; returns the markdown paths."""
    out = Path(out)
    check_paths(out, [p for output, r in reports for p in targets(output, r)])
    written = []
    for output, r in reports:
        for rel, content in r.files.items():
            _write_file(out / rel, content)
        atomic_write_text(out / f"{output}.md", r.markdown)
        written.append(out / f"{output}.md")
    return written
