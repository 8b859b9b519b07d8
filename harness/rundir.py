"""The run directory: its file names, its identity, its manifest, and the checks that make it trustworthy.

Every module that reads or writes a run directory takes its names and rules from here (`harness.train` writes one,
`harness.runner` plans over them, the reports read them), so what a run directory is lives in one place. Beside it:
meta.json's fields as a trial writes them (`harness.run_meta`), the status words (`harness.status`), and how a trial
claims the folder (`harness.run_claim`: checked, locked, cleared of a killed writer's temporaries).

  config.yaml        the fully resolved config; `comparable_config` of it is the run's identity
  evaluations.csv    EVAL_COLUMNS (+ success_rate for a success env)
  metrics.csv        training scalars every `log_every` steps
  meta.json          status, provenance, and once finished a `manifest`: {file: sha256} of every file the run wrote,
                     and a `seal`: the sha256 of every other field of meta.json itself (`sealed`)
  visits.npz         the replay buffer's observation histogram (bounded envs)
  agent.pt           the finished agent (`harness.agent_file`)
  checkpoint.pt      the resume state (a torch zip; `verify_checkpoint` checks its CRCs before it is loaded)
  progress, .lock    the latest step and the writer's lock: live state, never part of the record
  tb/                TensorBoard events (logger=tensorboard): a view of the CSVs, not part of the record

The manifest and the seal are what make a finished run checkable, and `verify_manifest` is the one check every reader
applies (reports, the planner, evaluate). A finished run is trusted only when all of this holds, else each failure is a
line naming the file:
  - meta.json has a manifest and a seal, and its fields (commit, wall time, `diverged`, the manifest itself ...) still
    give the seal: deleting the manifest, or a field, or editing one, is seen;
  - the manifest covers every file a reader reads (`SEALED_FILES`, and visits.npz where there is one);
  - every file it lists matches its sha256; only a `DETACHABLE` artefact (the agent, kept out of git for its size) may
    be absent, and then a reader that needs it (evaluate) says so;
  - meta.json's seed, algo and env are config.yaml's (a run copied under another seed's name is not that seed's run).
Files not in the manifest (a profile written later, a user's notes) are not checked and do not make a run altered.
A meta.json of any other status that holds a seal or a manifest must still give its seal (`record_problem`): editing a
finished run's status by hand does not turn its checks off.

What the seal is: by default the sha256 of meta.json's fields, unsigned. Anyone who can run the harness can recompute it,
so it catches accidents and hand edits, cut files and copies, not a forger. With HARNESS_SEAL_KEY set, seals are
HMAC-SHA256 with that key and say so (`seal_kind: hmac-sha256`, `seal_key_id`): a seal recomputed without the key does not
verify. A seal this environment cannot check (keyed without the key or with another one, unkeyed while a key is set) is
refused as such (`seal_problem`), never counted and never called altered.

Status: the words a run's status is said in, and how a dead `running` run is told from a live one, are
`harness.status`'s (re-exported here: `effective_status`, `pid_alive`, `host_name`).

Attempts: `meta.json`'s `attempts` lists every process that trained the run, oldest first, each with its commit, start, end,
status, the step it began at (`from_step`: 0, or the checkpoint it resumed) and the step it reached (`to_step`); since issue
33 also its host, pid, the command that launched it, the `sitting` (the reproduce.json entry, `harness.history.Sitting.id`,
of the command that launched it; null for a `train` alone) and `slurm_job_id` (null off Slurm). A resume
starts at the last checkpoint, so the steps an attempt trained past it are trained again by the next. A resume carries the
list on; a run that starts from step 0 (no checkpoint to resume) starts a new one. `commit` stays the last attempt's, and
`run_commits` gives them all, so a run trained under several commits is reported under each.
"""

from __future__ import annotations

import csv
import hashlib
import hmac
import json
import math
import os
import shutil
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path

import yaml

from .io import atomic_write, atomic_write_json, atomic_write_text, json_text
from .status import FINISHED, effective_status, host_name, pid_alive

__all__ = [
    "AGENT", "CHECKPOINT", "CONFIG", "DETACHABLE", "DIVERGENCE_FACTOR", "DIVERGENCE_RULE", "EVALUATIONS", "EVAL_COLUMNS", "LOCK", "META",
    "METRICS", "PROFILE", "PROGRESS", "SB3_MODEL", "SEAL", "SEALED_FILES", "SEAL_KEY", "TB", "VISITS",
    "atomic_write", "atomic_write_json", "atomic_write_text", "backfill_manifest", "checkpoint_step", "comparable_config", "copy_run",
    "earlier_attempts", "effective_status", "file_sha256", "finished_files_problem", "host_name", "key_id", "manifest_of", "meta_digest",
    "pid_alive", "read_config", "read_evaluation_rows", "read_meta", "record_problem", "run_commits", "seal_key", "seal_problem", "sealed",
    "verify_checkpoint", "verify_manifest",
]

CONFIG = "config.yaml"
EVALUATIONS = "evaluations.csv"
METRICS = "metrics.csv"
META = "meta.json"
CHECKPOINT = "checkpoint.pt"
AGENT = "agent.pt"
PROGRESS = "progress"
VISITS = "visits.npz"
LOCK = ".lock"
PROFILE = "profile.json"
TB = "tb"

EVAL_COLUMNS = ("step", "mean_return", "std_return")  # evaluations.csv's first columns (a success env adds success_rate)

# What meta.json's `diverged` flag means (harness.train raises it; the reports quote the rule beside the flagged runs).
DIVERGENCE_FACTOR = 10.0
DIVERGENCE_RULE = (
    f"a run is flagged as diverged when |q_mean| (the critics' mean Q on a minibatch, logged every log_every steps) "
    f"exceeds {DIVERGENCE_FACTOR:g} x R / (1 - gamma), R the largest |reward| seen in training so far: no true "
    f"discounted return can exceed R / (1 - gamma), so a critic {DIVERGENCE_FACTOR:g} times past it has diverged "
    f"even if every number is finite. The run still finishes; the flag is in the log, meta.json and the report.")

SB3_MODEL = "sb3_model.zip"  # an outside reference's agent (Stable-Baselines3's own format), where agent.pt is ours
SEAL = "seal"  # meta.json's key: the sha256 of its other fields (HMAC-SHA256 with HARNESS_SEAL_KEY's key, when set)
SEALED_FILES = (CONFIG, EVALUATIONS, METRICS)  # every reader of a finished run reads these: its manifest must cover them
DETACHABLE = frozenset({AGENT, SB3_MODEL})  # large artefacts a committed record may leave behind: absent is allowed, changed is not

NOT_IN_MANIFEST = frozenset({META, CHECKPOINT, PROGRESS, LOCK})  # meta.json holds the manifest; the rest is live state
NOT_IN_MANIFEST_DIRS = frozenset({TB})
IDENTITY_EXCLUDED = ("progress", "logger", "run_dir", "budget")


def _config_error(message: str) -> Exception:
    """The harness's one-line error (`ConfigError`), imported only when raised: `algorithms` imports torch, which a reader of
    run directories (a report) does not need."""
    from algorithms.config import ConfigError

    return ConfigError(message)


# --- identity -------------------------------------------------------------------------------------------------
def comparable_config(cfg: Mapping) -> dict:
    """Config keys that change results: not where progress is shown, where the scalars are also logged (`logger`) or where the
    run lives, nor the budget block (its values that matter are already resolved into the top-level keys; its
    `reproduce`/`sweep` plans do not touch a trial). Two runs with equal comparable configs are the same run."""
    return {k: v for k, v in cfg.items() if k not in IDENTITY_EXCLUDED}


# --- reading ----------------------------------------------------------------------------------------------------
def fresh_start_hint(run_dir: Path) -> str:
    return f"delete the run dir to start it afresh (rm -r {run_dir})"


def _read_run_file(run_dir: Path, name: str, parse, errors: tuple) -> dict | None:
    """A run dir's `name` parsed to a dict, None if there is none; an unreadable one is one line naming the file and the way out."""
    path = Path(run_dir) / name
    try:
        value = parse(path.read_text())
    except (FileNotFoundError, NotADirectoryError):
        return None
    except (OSError, *errors) as e:
        raise _config_error(f"{path}: unreadable ({type(e).__name__}: {str(e).splitlines()[0][:80]}); {fresh_start_hint(run_dir)}") from None
    if not isinstance(value, dict):
        raise _config_error(f"{path}: not a run's {name} (holds a {type(value).__name__}); {fresh_start_hint(run_dir)}")
    return value


def read_meta(run_dir: Path) -> dict | None:
    """`meta.json` of a run dir, None if there is none; an unreadable one is one line naming it."""
    return _read_run_file(run_dir, META, json.loads, (ValueError,))


def read_config(run_dir: Path) -> dict | None:
    """`config.yaml` of a run dir, None if there is none; an unreadable one is one line naming it."""
    return _read_run_file(run_dir, CONFIG, yaml.safe_load, (yaml.YAMLError,))


def _evaluation_table(run_dir: Path) -> tuple[list[str], list[list[str]]]:
    """`evaluations.csv` as (header, rows of values as written), blank lines dropped: the one parser of the file's text that
    every reader shares (`harness.records` checks it whole). A missing file raises FileNotFoundError."""
    with open(Path(run_dir) / EVALUATIONS, newline="") as f:
        lines = [row for row in csv.reader(f) if row]
    return (lines[0], lines[1:]) if lines else ([], [])


def read_evaluation_rows(run_dir: Path) -> list[dict[str, str]]:
    """`evaluations.csv` of a run dir as rows {column: value as written}, unchecked (`harness.records` reads it checked);
    a missing file raises FileNotFoundError."""
    header, rows = _evaluation_table(run_dir)
    return [dict(zip(header, row)) for row in rows]


def finished_files_problem(run_dir: Path, total_steps: int) -> str | None:
    """Why a run that says `finished` cannot be counted as finished (None if its files are whole): its evaluations
    must parse and reach `total_steps`, and its metrics must be there."""
    ev_path = Path(run_dir) / EVALUATIONS
    try:
        header, rows = _evaluation_table(run_dir)
        if header[: len(EVAL_COLUMNS)] != list(EVAL_COLUMNS) or not rows:
            return f"{ev_path.name} has no evaluations"
        last = rows[-1]
        if int(float(last[0])) != int(total_steps) or not all(math.isfinite(float(v)) for v in last[1:3]):
            return f"{ev_path.name} ends at step {last[0]}, not {total_steps}"
    except FileNotFoundError:
        return f"{ev_path.name} is missing"
    except (OSError, ValueError, IndexError, csv.Error):
        return f"{ev_path.name} is unreadable"
    if not (Path(run_dir) / METRICS).is_file():
        return f"{METRICS} is missing"
    return None


# --- manifest ---------------------------------------------------------------------------------------------------
_DIGESTS: dict[tuple, str] = {}  # (path, device, inode, size, mtime_ns) -> sha256: a command hashes each file once


def file_sha256(path: Path) -> str:
    """sha256 of a file, computed once per command for a file that has not changed since (same inode, size, mtime)."""
    st = os.stat(path)
    key = (os.path.abspath(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    if key not in _DIGESTS:
        digest = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        _DIGESTS[key] = digest.hexdigest()
    return _DIGESTS[key]


def _recorded_files(run_dir: Path) -> list[str]:
    """Every file of a run dir that is part of its record, as paths relative to it (posix), sorted: not meta.json, the
    checkpoint, the progress file or the lock, nothing under tb/, no hidden file (an atomic write's temporary)."""
    run_dir = Path(run_dir)
    names = []
    for root, dirs, files in os.walk(run_dir):
        rel_root = Path(root).relative_to(run_dir)
        if rel_root == Path("."):
            dirs[:] = [d for d in dirs if d not in NOT_IN_MANIFEST_DIRS]
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in files:
            rel = (rel_root / name).as_posix()
            if name.startswith(".") or rel in NOT_IN_MANIFEST or not os.path.isfile(os.path.join(root, name)):
                continue
            names.append(rel)
    return sorted(names)


def manifest_of(run_dir: Path, names: Iterable[str] | None = None) -> dict[str, str]:
    """{file: sha256} of `names` in `run_dir` (default: every file of its record, see `_recorded_files`)."""
    run_dir = Path(run_dir)
    names = _recorded_files(run_dir) if names is None else sorted(names)
    return {name: file_sha256(run_dir / name) for name in names}


# --- the seal ----------------------------------------------------------------------------------------------------
SEAL_KEY = "HARNESS_SEAL_KEY"  # the environment variable of a lab's key: when set, seals are HMAC-SHA256 with it
SEAL_KIND, SEAL_KEY_ID = "seal_kind", "seal_key_id"  # a keyed seal's fields (sealed with the rest); an unkeyed seal has neither
KEYED = "hmac-sha256"
SEAL_FIELDS = (SEAL, SEAL_KIND, SEAL_KEY_ID)


def seal_key() -> bytes | None:
    """The key of keyed seals, from HARNESS_SEAL_KEY (None when unset or empty: seals are plain sha256)."""
    key = os.environ.get(SEAL_KEY, "")
    return key.encode() if key else None


def key_id(key: bytes) -> str:
    """Which key sealed a record, without the key: the first 16 hex digits of HMAC(key, a fixed text). It tells a wrong key
    from an edit, and gives away nothing an HMAC seal does not (either lets one test a guessed key)."""
    return hmac.new(key, b"harness seal key id", hashlib.sha256).hexdigest()[:16]


def meta_digest(meta: Mapping, key: bytes | None = None) -> str:
    """sha256 of meta.json's fields but the seal, as JSON with sorted keys (HMAC-SHA256 with `key` when one is given): what
    `sealed` stores and a reader recomputes. Computed over the values as JSON gives them back, so a value written through
    `default=str` seals as it is read."""
    fields = json.loads(json_text({k: v for k, v in meta.items() if k != SEAL}))
    text = json.dumps(fields, sort_keys=True, separators=(",", ":")).encode()
    return hmac.new(key, text, hashlib.sha256).hexdigest() if key is not None else hashlib.sha256(text).hexdigest()


def sealed(meta: Mapping) -> dict:
    """`meta` with its seal: every writer of a sealed record (a finished run's meta.json, a profile) writes it through here.
    Unkeyed (the sha256 of its fields) unless HARNESS_SEAL_KEY is set; then keyed (HMAC-SHA256), and the record says so
    (`seal_kind`, `seal_key_id`), so that its reader knows which check it needs."""
    fields = {k: v for k, v in meta.items() if k not in SEAL_FIELDS}
    key = seal_key()
    if key is not None:
        fields |= {SEAL_KIND: KEYED, SEAL_KEY_ID: key_id(key)}
    return {**fields, SEAL: meta_digest(fields, key)}


def seal_problem(record: Mapping, what: str = META, when: str = "after the run finished", path: Path | str | None = None) -> str | None:
    """Why a record's seal does not hold, as a line starting with `what` (None when it holds; the caller says what having
    no seal means). A seal this environment cannot check is refused (`ConfigError` naming `path`, default `what`), not
    called altered: a keyed seal without HARNESS_SEAL_KEY, or with another key; an unkeyed seal while HARNESS_SEAL_KEY is
    set (anyone can recompute an unkeyed seal, so under a key it proves nothing); a seal kind this harness does not write."""
    kind, key, what_path = record.get(SEAL_KIND), seal_key(), path or what
    if kind not in (None, KEYED):
        raise _config_error(f"{what_path}: {SEAL_KIND}={kind!r}: not a seal this harness writes; allowed are {KEYED} (keyed, with "
                            f"{SEAL_KEY}) or none (an unkeyed sha256)")
    if kind == KEYED and key is None:
        raise _config_error(f"{what_path}: its seal is keyed ({KEYED}, with the key in {SEAL_KEY}), and {SEAL_KEY} is not set here, so it "
                            f"cannot be checked; set {SEAL_KEY} to the key it was sealed with")
    if kind == KEYED and record.get(SEAL_KEY_ID) != key_id(key):
        raise _config_error(f"{what_path}: sealed with another key than this {SEAL_KEY} (key id {record.get(SEAL_KEY_ID)!r}, this key's "
                            f"{key_id(key)!r}); set {SEAL_KEY} to the key it was sealed with")
    if kind is None and key is not None:
        raise _config_error(f"{what_path}: its seal is unkeyed (a sha256 anyone can recompute), and {SEAL_KEY} is set: under a key only "
                            f"a keyed seal is trusted; unset {SEAL_KEY} to check unkeyed seals as the checksums they are")
    if not hmac.compare_digest(str(record.get(SEAL)), meta_digest(record, key)):
        return f"{what}: its fields no longer give its seal (a field edited, added or removed {when}?)"
    return None


def _seal_problems(meta: Mapping, path: Path) -> list[str]:
    manifest = meta.get("manifest")
    if manifest is None:
        return [f"{META}: finished but has no manifest (a finished run records the sha256 of its files; without it nothing "
                f"it holds can be checked)"]
    if not isinstance(manifest, dict):
        return [f"{META}: its manifest is not a mapping of file to sha256"]
    if SEAL not in meta:
        return [f"{META}: finished but has no seal (the sha256 of its own fields; without it a field could be edited unseen)"]
    problem = seal_problem(meta, path=path)
    return [problem] if problem else []


def record_problem(meta: Mapping | None, run_dir: Path | None = None) -> str | None:
    """Why a meta.json of any status cannot be trusted as it lies, whatever its status says (None: nothing seen): a sealed
    meta.json (or one holding a manifest, which only a finished run writes) whose seal does not hold. A finished run is
    checked whole by `verify_manifest`; this is the check for the rest, so that editing a finished run's status by hand
    does not turn off its seal."""
    if not meta or (SEAL not in meta and "manifest" not in meta):
        return None
    if SEAL not in meta:
        return f"{META}: holds a manifest but no seal (a finished run's record, its seal removed?)"
    return seal_problem(meta, when="after it was sealed", path=Path(run_dir) / META if run_dir is not None else None)


def _identity_problems(run_dir: Path, meta: Mapping) -> list[str]:
    """meta.json's seed, algo and env against config.yaml's: a run copied under another seed's (or algo's) name disagrees."""
    try:
        config = yaml.safe_load((Path(run_dir) / CONFIG).read_text())
    except (OSError, yaml.YAMLError):
        return []  # the config's own problem is named by whoever reads it
    if not isinstance(config, Mapping):
        return []
    algo, env = config.get("algo"), config.get("env")
    theirs = {"seed": config.get("seed"), "algo": algo.get("name") if isinstance(algo, Mapping) else None,
              "env": env.get("id") if isinstance(env, Mapping) else None}
    return [f"{META}: {key}={meta[key]!r} but {CONFIG} says {want!r} (a run copied under another name?)"
            for key, want in theirs.items() if key in meta and meta[key] != want]


def verify_manifest(run_dir: Path, meta: Mapping) -> list[str]:
    """Why the finished run in `run_dir` cannot be trusted as it lies (empty: it can): see the module's docstring for
    each rule. Every problem is one line naming the file."""
    problems = _seal_problems(meta, Path(run_dir) / META)
    if problems:
        return problems
    manifest = meta["manifest"]
    present = set(_recorded_files(run_dir))
    needed = [*SEALED_FILES, *([VISITS] if VISITS in present else [])]
    problems += [f"{META}: its manifest does not cover {name}, which every reader reads" for name in needed if name not in manifest]
    for name, digest in sorted(manifest.items()):
        path = Path(run_dir) / name
        try:
            actual = file_sha256(path)
        except FileNotFoundError:
            if name not in DETACHABLE:
                problems.append(f"{name}: missing (listed in the manifest in {META})")
            continue
        except OSError as e:
            problems.append(f"{name}: unreadable ({e.strerror})")
            continue
        if actual != digest:
            problems.append(f"{name}: sha256 differs from the manifest in {META} (edited after the run finished?)")
    return problems + _identity_problems(run_dir, meta)


def backfill_manifest(run_dir: Path) -> bool:
    """One-off, for runs that finished before the manifest (or the seal) existed: add what is missing of `manifest` (from
    its files as they are) and `seal` to a finished run's meta.json, and change nothing else (keys sorted, as the writer
    writes them). Returns whether it wrote: a run that is not finished, or is already sealed, is left as it is."""
    run_dir = Path(run_dir)
    meta = read_meta(run_dir)
    if meta is None or meta.get("status") != FINISHED or SEAL in meta:
        return False
    meta.setdefault("manifest", manifest_of(run_dir))
    atomic_write_json(run_dir / META, sealed(meta))
    return True


# --- attempts ----------------------------------------------------------------------------------------------------
def earlier_attempts(meta: Mapping | None, run_dir: Path) -> list[dict]:
    """The attempts a new process continues: those of the previous `meta.json` while its checkpoint is there to resume
    (none when the run starts from step 0, or was finished). The last one gets the status its process left (`interrupted` for
    a dead pid). A `meta.json` from before attempts were recorded gives its one attempt, said to be the last only."""
    if not meta or meta.get("status") == FINISHED or not (Path(run_dir) / CHECKPOINT).is_file():
        return []
    if isinstance(meta.get("attempts"), list):
        attempts = [dict(a) for a in meta["attempts"] if isinstance(a, Mapping)]
    else:
        attempts = [{"commit": meta.get("commit"), "started": meta.get("started"), "from_step": None,
                     "note": "recorded before attempts were: any earlier attempt is not on disk"}]
    if attempts and "status" not in attempts[-1]:
        attempts[-1]["status"] = effective_status(meta, run_dir)
    return attempts


def run_commits(meta: Mapping | None) -> list[str]:
    """Every commit a run was trained under, oldest first without repeats: its attempts', else its one `commit`."""
    if not meta:
        return []
    found = [a.get("commit") for a in meta.get("attempts") or [] if isinstance(a, Mapping)] + [meta.get("commit")]
    return list(dict.fromkeys(str(c) for c in found if c))


# --- checkpoint ----------------------------------------------------------------------------------------------------
def verify_checkpoint(path: Path) -> None:
    """Check every entry of a checkpoint (a torch zip) against its CRC: `torch.load` does not, so bytes changed on disk would
    resume silently into other results. A corrupted, cut or non-zip file raises `ConfigError` naming it and the way out."""
    path = Path(path)
    way_out = f"delete it to restart this run from step 0 (rm {path})"
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
    except FileNotFoundError:
        raise _config_error(f"{path}: no checkpoint here; {way_out}") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError) as e:
        raise _config_error(f"{path}: not a readable checkpoint ({type(e).__name__}: {str(e)[:100]}); {way_out}") from None
    if bad is not None:
        raise _config_error(f"{path}: corrupted (entry {bad} fails its CRC check: the file changed after it was written); {way_out}")


def checkpoint_step(run_dir: Path) -> int | None:
    """The step a resume of this run would start from (its checkpoint's), None if it has no readable checkpoint. Memory-mapped:
    the replay buffer in it is not read."""
    import torch

    try:
        return int(torch.load(Path(run_dir) / CHECKPOINT, map_location="cpu", weights_only=True, mmap=True)["step"])
    except Exception:  # missing, cut, foreign: the resume itself says which; an estimate only needs to know it cannot tell
        return None


# --- copy ---------------------------------------------------------------------------------------------------------
def copy_run(source_dir: Path, twin_dir: Path, config: Mapping | None = None) -> dict:
    """Give `twin_dir` the record of the finished run in `source_dir` (the same config elsewhere: the same run, trained once):
    its files (agent.pt, visits.npz, the CSVs ... everything `_recorded_files` lists), `config` as its config.yaml (default:
    the source's), and its meta.json with `copied_from`. A source with a manifest must match it (an altered run is not
    copied), and the twin gets its own. Returns the twin's meta."""
    source_dir, twin_dir = Path(source_dir), Path(twin_dir)
    meta = read_meta(source_dir)
    if meta is None:
        raise _config_error(f"{source_dir}: no {META}; not a run directory to copy")
    problems = verify_manifest(source_dir, meta)
    if problems:
        raise _config_error(f"{source_dir}: altered since it finished ({problems[0]}); not copied to {twin_dir}")
    twin_dir.mkdir(parents=True, exist_ok=True)
    (twin_dir / CHECKPOINT).unlink(missing_ok=True)
    for name in _recorded_files(source_dir):
        if name == CONFIG:
            continue
        atomic_write(twin_dir / name, lambda tmp, src=source_dir / name: shutil.copyfile(src, tmp))
    if config is None:
        atomic_write(twin_dir / CONFIG, lambda tmp: shutil.copyfile(source_dir / CONFIG, tmp))
    else:
        atomic_write_text(twin_dir / CONFIG, yaml.safe_dump(dict(config), sort_keys=False))
    meta["copied_from"] = str(source_dir)  # same config, same seed: the same run, trained once
    if "manifest" in meta:  # what the source's manifest lists and the twin holds (a detached agent stays detached)
        meta["manifest"] = manifest_of(twin_dir, {n for n in meta["manifest"] if (twin_dir / n).is_file()} | {CONFIG})
    meta = sealed(meta) if SEAL in meta or meta.get("status") == FINISHED else meta
    atomic_write_json(twin_dir / META, meta)
    return meta

