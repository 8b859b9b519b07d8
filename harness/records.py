"""A run directory read once and checked: `RunRecord`, the only thing a report counts.

`load_record(run_dir, expected_config)` reads config.yaml, meta.json, evaluations.csv, metrics.csv and visits.npz
(names and identity from `harness.rundir`) and checks them strictly; whatever does not hold is a one-line problem that
names the file. A run is *counted* as a finished run of the experiment only when its meta.json says `finished` and it has
no problem:

  meta.json        parses to a mapping; its status is read by `harness.status.effective_status` (a `running` run whose process
                   is dead is `interrupted`); a finished run passes `rundir.verify_manifest` (sealed, its manifest covering
                   every file read here and matching each, its seed/algo/env those of config.yaml), else it is `altered`;
                   a meta.json of another status that holds a seal (or a manifest) whose seal does not hold is `altered` too
                   (`rundir.record_problem`: a finished run's status edited by hand)
  config.yaml      parses to a mapping; with `expected_config` (the trial the report plans), its comparable config is
                   the same (a hand-edited config.yaml is another run, not this trial's)
  evaluations.csv  exactly EVAL_COLUMNS (+ success_rate where the config says env.success), whole lines (every row has
                   every field, the file ends with a newline), finite values, steps from 0, strictly increasing, and for a
                   finished run reaching total_steps
  metrics.csv      there for a finished run, and whole lines (its values may be empty or nan: a metric not logged yet)
  visits.npz       where present, readable with its counts and edges

Nothing here imports torch or gymnasium: a report is rendered from records alone.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from algorithms.config import ConfigError

from .rundir import CONFIG, EVAL_COLUMNS, EVALUATIONS, META, METRICS, VISITS, comparable_config, record_problem, verify_manifest
from .status import ALTERED, FINISHED, MISSING, UNREADABLE, effective_status
from .success import end_step

SUCCESS_COLUMN = "success_rate"  # evaluations.csv of an env whose config says env.success (harness.train writes it)


@dataclass
class RunRecord:
    """One run directory as read from disk. `status`: meta.json's status read honestly (`harness.status.effective_status`),
    `altered` when a file does not match the manifest, `unreadable` for a meta.json that does not parse, `missing`
    without one. `problems`: one line each, naming the file. The derived fields come from the stored config.yaml (None
    without one): reports read N and beta here, never from a variant's display label."""

    run_dir: Path
    config: dict | None
    meta: dict | None
    status: str
    evaluations: pd.DataFrame | None
    metrics: pd.DataFrame | None
    visits: dict | None = None  # {"counts", "x_edges", "y_edges"} from visits.npz
    problems: list[str] = field(default_factory=list)
    algo: str | None = None
    n_heads: int | None = None  # N (Multi-TD3), K (DBDDPG); 1 for a one-actor algorithm
    beta: float | None = None  # Multi-TD3's potential penalty weight; None where the algorithm has none
    env_id: str | None = None
    seed: int | None = None
    total_steps: int | None = None

    @property
    def counted(self) -> bool:
        """A finished run of the experiment: meta.json says finished, and every check above holds."""
        return self.status == FINISHED and not self.problems

    @property
    def flagged(self) -> bool:
        """Says (or said) finished, but is not counted: altered, or a problem in its files."""
        return self.status == ALTERED or (self.status == FINISHED and bool(self.problems))

    @property
    def problem(self) -> str:
        """Every problem on one line."""
        return "; ".join(self.problems)


def derived(cfg: Mapping | None) -> dict:
    """The record's derived fields from a config: algo, n_heads, beta, env_id, seed, total_steps (None where absent)."""
    cfg = cfg if isinstance(cfg, Mapping) else {}
    algo = cfg.get("algo") if isinstance(cfg.get("algo"), Mapping) else {}
    env = cfg.get("env") if isinstance(cfg.get("env"), Mapping) else {}
    name = algo.get("name")

    def number(value, kind):
        try:
            return kind(value) if value is not None else None
        except (TypeError, ValueError):
            return None

    return {"algo": name, "n_heads": number(algo.get("n_heads", 1 if name else None), int), "beta": number(algo.get("beta"), float),
            "env_id": env.get("id"), "seed": number(cfg.get("seed"), int), "total_steps": number(cfg.get("total_steps"), int)}


def _one_line(e: Exception) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0][:80]}" if text else type(e).__name__


def _read_mapping(path: Path, parse, problems: list[str]) -> dict | None:
    """A mapping from `path`; None and a problem if it does not parse to one, None alone if there is no file."""
    try:
        value = parse(path.read_text())
    except (FileNotFoundError, NotADirectoryError):
        return None
    except (OSError, UnicodeDecodeError, ValueError, yaml.YAMLError) as e:
        problems.append(f"{path.name}: unreadable ({_one_line(e)}; cut or edited?)")
        return None
    if not isinstance(value, dict):
        problems.append(f"{path.name}: not a run's {path.name} (holds a {type(value).__name__})")
        return None
    return value


def _whole_lines(path: Path, problems: list[str]) -> str | None:
    """The text of a CSV whose every line is whole: it ends with a newline and every row has the header's number of fields."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        problems.append(f"{path.name}: unreadable ({_one_line(e)})")
        return None
    if not text:
        problems.append(f"{path.name}: empty")
        return None
    if not text.endswith("\n"):
        problems.append(f"{path.name}: does not end with a newline (cut mid-line?)")
        return None
    rows = list(csv.reader(io.StringIO(text)))
    width = len(rows[0])
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != width:
            problems.append(f"{path.name}: line {i} has {len(row)} field(s), the header {width} (a row cut or edited?)")
            return None
    return text


def _diff_keys(a: Mapping, b: Mapping, prefix: str = "") -> list[str]:
    """Dotted keys where two nested mappings differ."""
    out = []
    for k in sorted(set(a) | set(b), key=str):
        x, y = a.get(k), b.get(k)
        if isinstance(x, Mapping) and isinstance(y, Mapping):
            out += _diff_keys(x, y, f"{prefix}{k}.")
        elif x != y:
            out.append(f"{prefix}{k}")
    return out


_ABSENT = object()


def _lookup(cfg: Mapping, dotted: str):
    for part in dotted.split("."):
        cfg = cfg.get(part, _ABSENT) if isinstance(cfg, Mapping) else _ABSENT
    return cfg


def _check_config(config: dict, expected: Mapping, problems: list[str]) -> None:
    mine, theirs = comparable_config(config), comparable_config(expected)
    if mine != theirs:
        keys = _diff_keys(mine, theirs)

        def one(k: str) -> str:
            have, want = _lookup(mine, k), _lookup(theirs, k)
            return f"no {k} (the trial's: {want!r})" if have is _ABSENT else f"{k}={have!r} (the trial's: {'none' if want is _ABSENT else repr(want)})"

        shown = ", ".join(one(k) for k in keys[:3])
        more = f" and {len(keys) - 3} more" if len(keys) > 3 else ""
        # A key the run's config lacks is most often one added to the harness after the run was trained.
        why = "written before the harness had that key, edited, or another run?" if any(_lookup(mine, k) is _ABSENT for k in keys) else "edited, or another run?"
        problems.append(f"{CONFIG}: another config than the trial's: {shown}{more} ({why})")


def _read_evaluations(path: Path, config: Mapping | None, finished: bool, problems: list[str], end: int | None = None) -> pd.DataFrame | None:
    if not path.exists():
        if finished and not any(p.startswith(f"{EVALUATIONS}: missing") for p in problems):  # the manifest check may have said it
            problems.append(f"{EVALUATIONS}: missing")
        return None
    text = _whole_lines(path, problems)
    if text is None:
        return None
    ev = pd.read_csv(io.StringIO(text))
    problem = _evaluations_shape_problem(ev, config)
    if problem is None:
        values = ev.apply(pd.to_numeric, errors="coerce").to_numpy(float)
        problem = _not_finite_problem(ev, values, text) or _evaluations_values_problem(ev, values[:, 0], end if finished else None)
    if problem is not None:
        problems.append(f"{EVALUATIONS}: {problem}")
        return None
    return ev


def _evaluations_shape_problem(ev: pd.DataFrame, config: Mapping | None) -> str | None:
    """Why evaluations.csv's columns or length are not a run's (None if they are)."""
    expected = [*EVAL_COLUMNS, *([SUCCESS_COLUMN] if config is not None and (config.get("env") or {}).get("success") else [])]
    if list(ev.columns) != expected:
        return f"columns {','.join(map(str, ev.columns))}, expected {','.join(expected)}"
    if not len(ev):
        return "no evaluations"
    return None


def _not_finite_problem(ev: pd.DataFrame, values: np.ndarray, text: str) -> str | None:
    """The first value of evaluations.csv that is not a finite number, as written in the file (None if every one is)."""
    bad = ~np.isfinite(values)
    if not bad.any():
        return None
    row, col = map(int, np.argwhere(bad)[0])
    raw = list(csv.reader(io.StringIO(text)))[row + 1][col]  # as written in the file
    return f"{ev.columns[col]} is {raw or 'empty'} on line {row + 2} ({int(bad.any(axis=1).sum())} row(s) not finite)"


def _evaluations_values_problem(ev: pd.DataFrame, steps: np.ndarray, end: tuple[int, str] | None) -> str | None:
    """Why finite evaluations are not a run's (None if they are): steps whole from 0 and strictly increasing, a finished
    run's last at its end (`end`: the step and what it is; see `_end_of`), success rates in [0, 1]."""
    if not (steps == np.round(steps)).all() or steps[0] != 0 or (np.diff(steps) <= 0).any():
        return (f"steps {', '.join(f'{s:g}' for s in steps[:6])}{' ...' if len(steps) > 6 else ''}: "
                "expected whole numbers from 0, strictly increasing")
    if end is not None and int(steps[-1]) != end[0]:
        return f"ends at step {int(steps[-1])}, not at {end[1]}={end[0]}"
    if SUCCESS_COLUMN in ev and not ev[SUCCESS_COLUMN].between(0, 1).all():
        return f"{SUCCESS_COLUMN} outside [0, 1]"
    return None


def _end_of(config: Mapping | None, meta: Mapping | None) -> tuple[int, str] | None:
    """The step a finished run's evaluations must end at, and its name: total_steps, or where a solved run stopped
    (`harness.success.end_step`); None where the config says no total_steps. A config whose solved rule does not parse is
    held to total_steps (its difference from the trial's config is a problem of its own)."""
    total = derived(config)["total_steps"]
    if total is None:
        return None
    try:
        end = end_step(config, meta, total)
    except ConfigError:
        end = total
    return (end, "total_steps") if end == total else (end, "the step it stopped at once solved (meta.json's stopped_solved)")


def _read_metrics(path: Path, finished: bool, problems: list[str]) -> pd.DataFrame | None:
    if not path.exists():
        if finished and not any(p.startswith(f"{METRICS}: missing") for p in problems):
            problems.append(f"{METRICS}: missing")
        return None
    text = _whole_lines(path, problems)
    return None if text is None else pd.read_csv(io.StringIO(text))


def _read_visits(path: Path, problems: list[str]) -> dict | None:
    if not path.exists():
        return None
    try:
        with np.load(path) as z:
            visits = {k: z[k] for k in ("counts", "x_edges", "y_edges")}
    except (OSError, ValueError, KeyError, EOFError) as e:
        problems.append(f"{VISITS}: unreadable ({_one_line(e)})")
        return None
    return visits


def _altered(run_dir: Path, meta: dict | None, finished: bool) -> list[str]:
    """Why the record differs from its seal: a finished run's whole check (`rundir.verify_manifest`), and for any other
    status the seal it still holds (`rundir.record_problem`: a finished run's status edited by hand is altered, whatever
    the status now says)."""
    if finished:
        return verify_manifest(run_dir, meta)
    problem = record_problem(meta, run_dir)
    return [problem] if problem else []


def load_record(run_dir: Path | str, expected_config: Mapping | None = None) -> RunRecord:
    """The run in `run_dir`, read once and checked (see the module's docstring). `expected_config`: the config of the trial
    this run should be; a stored config.yaml whose comparable config differs is a problem. Never raises on what it reads;
    a seal this environment cannot check (HARNESS_SEAL_KEY unset for a keyed seal, say) is refused (`rundir.seal_problem`)."""
    run_dir = Path(run_dir)
    problems: list[str] = []
    meta = _read_mapping(run_dir / META, json.loads, problems)
    status = (UNREADABLE if problems else MISSING) if meta is None else effective_status(meta, run_dir)
    config = _read_mapping(run_dir / CONFIG, yaml.safe_load, problems)
    finished = status == FINISHED
    if config is None and finished and not any(p.startswith(CONFIG) for p in problems):
        problems.append(f"{CONFIG}: missing")
    if config is not None and expected_config is not None:
        _check_config(config, expected_config, problems)
    altered = _altered(run_dir, meta, finished)
    if altered:
        problems += altered
        status = ALTERED
    fields = derived(config)
    if fields["total_steps"] is None and expected_config is not None:  # no stored config: the planned length
        fields = {**fields, "total_steps": derived(expected_config)["total_steps"]}
    known = config if config is not None else expected_config
    evaluations = _read_evaluations(run_dir / EVALUATIONS, known, finished, problems, _end_of(known, meta))
    metrics = _read_metrics(run_dir / METRICS, finished, problems)
    visits = _read_visits(run_dir / VISITS, problems)
    return RunRecord(run_dir, config, meta, status, evaluations, metrics, visits, problems, **fields)

