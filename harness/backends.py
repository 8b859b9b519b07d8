"""The trial backends, in one place: name -> `Backend`. `reproduce` and `sweeps` ask this module (`get`, `names`,
`help_text`) instead of branching on a backend's name.

    loky    local processes (joblib's loky); `--jobs` of them at once, checked against this machine's free memory
    dask    joblib's Dask backend: a local cluster, or the scheduler at `--scheduler` (any machines that share the disk)
    slurm   one trial = one Slurm array task, submitted through submitit (`pip install -e '.[slurm]'`); cluster settings
            from `--cluster NAME|FILE.yaml` (harness/conf/cluster/NAME.yaml, `Cluster`)

On loky and dask a worker process runs several trials in turn, one at a time (`reuses_workers`; a trial closes its envs
and seeds itself, but shares the process with the trials before it). On slurm each trial is its own job and process.
Whatever the backend, a trial resumes byte-identically from its checkpoint when it runs again (`harness.train.run_trial`),
which is what makes a requeued or rescheduled trial safe.

Slurm, signals and requeue: submitit asks Slurm for USR2 `signal_delay_s` before the time limit (`--signal`); its
`Checkpointable` handler requeues the job (`scontrol requeue`, through submitit) and the trial, stopped by `Requeued`,
records itself `interrupted` and resumes from its last periodic checkpoint in the next job. SIGTERM (a preemption, a
`scontrol requeue`, a cancel) ends the trial the same way; Slurm requeues it (preemption's REQUEUE mode, scontrol
requeue) or, cancelled, the client reports it from its record. A SIGKILL (a lost node) leaves the last checkpoint.
The client takes progress from the job folder and Slurm's queue (`squeue`: submitit's own state reads UNKNOWN without
accounting, and its sacct call prints a warning at every poll), and results from submitit's result files.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import os
import re
import signal
import subprocess
import sys
import time
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from .config import ConfigError

DEFAULT = "loky"


class Backend(ABC):
    """How the trials of one command run. `check(args)` refuses, in one line, what this backend cannot do, before any
    work or file; `run(fn, items, ...)` yields `fn(item)` for every item as each finishes (any order)."""

    name: str = ""
    reuses_workers: bool = True  # a worker process runs several trials in turn
    local_memory: bool = False  # `--jobs` trials train at once on this machine: checked against its free memory
    takes_scheduler: bool = False  # --scheduler means something here
    takes_cluster: bool = False  # --cluster means something here
    owns_processes: bool = True  # the trials are this command's child processes: its SIGTERM is passed on to them
    runs_elsewhere: bool = False  # the trials train on other machines: their device and memory are not checked on this one
    install_hint: str | None = None

    @abstractmethod
    def describe(self) -> str:
        """One line for --help."""

    def check(self, args) -> str | None:
        """Refusals before any work: options this backend does not take, a missing library, an unreachable service. Returns
        a note for the plan (what could not be checked), or None."""
        scheduler, cluster = getattr(args, "scheduler", None), getattr(args, "cluster", None)
        if scheduler is not None and not self.takes_scheduler:
            raise ConfigError(f"--scheduler={scheduler!r}: only with --backend dask (the {self.name} backend {self._where()})")
        if cluster is not None and not self.takes_cluster:
            raise ConfigError(f"--cluster={cluster!r}: only with --backend slurm (the {self.name} backend {self._where()})")

    def trial_overrides(self, args) -> list[str]:
        """Overrides this backend gives every trial (the slurm backend's device=cuda, where its cluster asks for GPUs)."""
        return []

    def plan_lines(self, rows: list, cluster: str | None = None) -> list[str]:
        """Lines `--dry-run` adds to the plan: `rows` are (trial spec, estimated seconds to train it). None by default."""
        return []

    def _where(self) -> str:
        return "runs on this machine" if self.local_memory else "takes no such option"

    def check_trials(self, specs: list, jobs: int, cluster: str | None = None) -> None:  # noqa: B027 (optional hook)
        """Refusals that need the composed trials (`runner.TrialSpec`s): memory, above all. Nothing by default."""

    @contextlib.contextmanager
    def context(self, jobs: int, scheduler: str | None = None) -> Iterator[None]:
        """The joblib configuration under which `joblib.Parallel` runs on this backend."""
        yield

    def run(self, fn: Callable, items: Iterable, jobs: int, scheduler: str | None = None, **kwargs) -> Iterator:
        """`fn(item)` for every item, yielded as each finishes; a worker's exception is raised here."""
        from joblib import Parallel, delayed

        with self.context(jobs, scheduler):
            yield from Parallel(return_as="generator_unordered")(delayed(fn)(x) for x in items)


class Loky(Backend):
    name, reuses_workers, local_memory = "loky", True, True

    def describe(self) -> str:
        return ("loky: local processes, --jobs at once (--workers for a sweep; default: one per core); a worker process runs several "
                "trials in turn, one at a time (reproduce --jobs 1: each trial in a new process)")

    _environ: dict | None = None  # os.environ as the reusable workers were started with

    @contextlib.contextmanager
    def context(self, jobs: int, scheduler: str | None = None) -> Iterator[None]:
        """loky's reusable workers keep the environment they were started with: where os.environ has changed since (a
        PYTHONPATH naming a user's env module, set by a second command in one process), they are shut down first, so
        the trials see what this command sees."""
        import joblib
        from joblib.externals.loky import get_reusable_executor

        if Loky._environ is not None and Loky._environ != dict(os.environ):
            get_reusable_executor().shutdown(wait=True)
        Loky._environ = dict(os.environ)
        with joblib.parallel_config(backend="loky", n_jobs=jobs, inner_max_num_threads=1):
            yield

    def run(self, fn: Callable, items: Iterable, jobs: int, scheduler: str | None = None, **kwargs) -> Iterator:
        if jobs == 1:  # joblib would run n_jobs=1 in this process: still one process per trial
            from .isolate import in_fresh_process

            fn = functools.partial(in_fresh_process, fn)
        yield from super().run(fn, items, jobs, scheduler)

    def check_trials(self, specs: list, jobs: int, cluster: str | None = None) -> None:
        """`jobs` trials train at once on this machine: together they must fit in its free memory (each alone was checked
        when its config was validated)."""
        if not specs:
            return
        from . import config as harness_config
        from .envs import check_env_spaces

        def need(s) -> float:
            return sum(harness_config.memory_need(s.config["algo"], *check_env_spaces(s.config["env"]["id"])).values())

        largest = max(specs, key=need)
        harness_config.check_memory(largest.config["algo"], *check_env_spaces(largest.config["env"]["id"]), largest.config["device"],
                                    copies=min(jobs, len(specs)), option="--jobs")


class Dask(Backend):
    name, reuses_workers, takes_scheduler = "dask", True, True
    install_hint = "pip install -e '.[dask]'"
    timeout_s = 3.0

    def describe(self) -> str:
        return ("dask: joblib's Dask backend, a local cluster or the one at --scheduler; a worker process runs several trials in turn, "
                f"one at a time ({self.install_hint})")

    def check(self, args) -> None:
        """Dask must be installed, and a scheduler address must answer now (a TCP connect with a short timeout), not after
        Dask's 30 s."""
        super().check(args)
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise ConfigError(f"--backend=dask: needs dask[distributed]; {self.install_hint}") from None
        scheduler = getattr(args, "scheduler", None)
        if scheduler is not None:
            check_scheduler(scheduler, self.timeout_s)

    @contextlib.contextmanager
    def context(self, jobs: int, scheduler: str | None = None) -> Iterator[None]:
        import joblib

        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError(f"--backend=dask: needs dask[distributed]; {self.install_hint}") from None
        cluster = None if scheduler else LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(scheduler or cluster)
        try:
            with joblib.parallel_config(backend="dask", n_jobs=jobs):
                yield
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def check_scheduler(scheduler: str, timeout_s: float = 3.0) -> None:
    """A Dask scheduler address that answers as one within `timeout_s` (`plan.check_backend`'s rule, moved here)."""
    import socket

    m = re.fullmatch(r"(?:(\w+)://)?\[?([^\[\]/]+?)\]?(?::(\d+))?/?", scheduler)
    if not m or (m.group(1) or "tcp") not in ("tcp", "tls"):
        raise ConfigError(f"--scheduler={scheduler!r}: expected a scheduler address like tcp://HOST:8786")
    host, port = m.group(2), int(m.group(3) or 8786)
    hint = "start the scheduler there (dask scheduler) or leave --scheduler out for a local cluster"
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as e:
        raise ConfigError(f"--scheduler={scheduler!r}: nothing answers at {host}:{port} within {timeout_s:g} s ({e.strerror or e}); {hint}") from None
    from dask.distributed import Client  # something listens there: it must speak Dask (a proxy accepts, then sends garbage)

    try:
        Client(scheduler, timeout=f"{timeout_s:g}s").close()
    except Exception as e:  # noqa: BLE001 (TimeoutError, OSError, a MemoryError from a garbage handshake: all mean the same here)
        raise ConfigError(f"--scheduler={scheduler!r}: {host}:{port} does not answer as a Dask scheduler within {timeout_s:g} s "
                          f"({type(e).__name__}); {hint}") from None


# --- Slurm ---------------------------------------------------------------------------------------------------------
def _optional_text(v) -> bool:
    return v is None or (isinstance(v, str) and bool(v.strip()) and not any(c.isspace() for c in v))


def _sbatch_ok(item) -> bool:
    name, value = item
    named = isinstance(name, str) and bool(name) and all(c.isalnum() or c in "-_" for c in name)
    return named and (value is True or (isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value))
                      or (isinstance(value, str) and bool(value) and "\n" not in value))


def _whole(low: int, high: int | None = None) -> Callable:
    return lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= low and (high is None or v <= high)


RULES: dict[str, tuple[str, Callable]] = {  # key -> (what is allowed, its test)
    "partition": ("null (Slurm's default) or a partition name that sinfo lists", _optional_text),
    "account": ("null or an account name (no spaces)", _optional_text),
    "qos": ("null or a QOS name (no spaces)", _optional_text),
    "time_limit_min": ("a whole number of minutes from 1 to 525600", _whole(1, 525_600)),
    "cpus_per_task": ("a whole number from 1 to 1024", _whole(1, 1024)),
    "mem_gb": ("a number of GB above 0 and at most 65536",
               lambda v: isinstance(v, int | float) and not isinstance(v, bool) and 0 < v <= 65536 and math.isfinite(v)),
    "gpus_per_node": ("a whole number from 0 to 64", _whole(0, 64)),
    "constraint": ("null or a Slurm constraint expression (no spaces)", _optional_text),
    "array_parallelism": ("a whole number from 1 to 100000", _whole(1, 100_000)),
    "signal_delay_s": ("a whole number of seconds from 10, below time_limit_min", _whole(10)),
    "setup": ("a list of shell lines (text)", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v)),
    "sbatch": ("a mapping of further sbatch options: a long name without -- to a value (text on one line, a number, or true "
               "for a bare flag), e.g. {exclude: node3, mail-type: END}", lambda v: isinstance(v, dict) and all(map(_sbatch_ok, v.items()))),
}
# sbatch options that submitit or these settings write themselves (by their own key above): refused under `sbatch`
SBATCH_SET = {"job-name": "the harness", "partition": "partition", "account": "account", "qos": "qos", "time": "time_limit_min",
              "cpus-per-task": "cpus_per_task", "mem": "mem_gb", "gpus-per-node": "gpus_per_node", "constraint": "constraint",
              "signal": "signal_delay_s", "array": "array_parallelism", "nodes": "the harness (1)", "ntasks-per-node": "the harness (1)",
              "output": "submitit", "error": "submitit", "open-mode": "submitit", "wckey": "submitit"}
MAX_REQUEUES = 1000  # submitit's max_num_timeout: a trial longer than one job spans as many jobs as it needs


@dataclass(frozen=True)
class Cluster:
    """The Slurm settings of one `--cluster`, every key checked (`load_cluster`)."""

    source: str
    partition: str | None = None
    account: str | None = None
    qos: str | None = None
    time_limit_min: int = 180
    cpus_per_task: int = 1
    mem_gb: float = 4
    gpus_per_node: int = 0
    constraint: str | None = None
    array_parallelism: int = 64
    signal_delay_s: int = 120
    setup: tuple[str, ...] = field(default_factory=tuple)
    sbatch: tuple[tuple[str, object], ...] = field(default_factory=tuple)  # (option, value): `#SBATCH --option=value`

    def executor_parameters(self) -> dict:
        """submitit.SlurmExecutor's parameters for these settings (a key left null is left to Slurm)."""
        p = {"time": self.time_limit_min, "cpus_per_task": self.cpus_per_task, "mem": f"{int(math.ceil(self.mem_gb * 1024))}MB",
             "array_parallelism": self.array_parallelism, "signal_delay_s": self.signal_delay_s, "setup": list(self.setup),
             "ntasks_per_node": 1, "nodes": 1}
        p.update({k: getattr(self, k) for k in ("partition", "account", "qos", "constraint") if getattr(self, k) is not None})
        if self.gpus_per_node:
            p["gpus_per_node"] = self.gpus_per_node
        if self.sbatch:
            p["additional_parameters"] = dict(self.sbatch)
        return p

    def trial_overrides(self) -> list[str]:
        """What every trial's config gets from these settings: device=cuda where the jobs ask for GPUs."""
        return ["device=cuda"] if self.gpus_per_node else []


def cluster_names() -> list[str]:
    from .config import conf_files

    return sorted(conf_files("cluster"))


def cluster_path(name: str | None) -> Path:
    """`--cluster NAME` (harness/conf/cluster/NAME.yaml, or HARNESS_EXTRA_CONF's) or `--cluster FILE.yaml`; default: default."""
    from .config import conf_files

    name = name or "default"
    if name.endswith((".yaml", ".yml")) or os.sep in name:
        path = Path(name)
        if not path.is_file():
            raise ConfigError(f"--cluster={name!r}: no such file; allowed is a cluster name ({', '.join(cluster_names())}) or a .yaml file")
        return path
    files = conf_files("cluster")
    if name not in files:
        raise ConfigError(f"--cluster={name!r}: no cluster of that name; allowed are {', '.join(sorted(files))} "
                          "(harness/conf/cluster), or the path of a .yaml file")
    return files[name]


def load_cluster(name: str | None = None, partitions: Callable[[], list[str]] | None = None) -> Cluster:
    """The checked settings of `--cluster` (see `cluster_path`): an unknown key, a bad value, a signal delay not below the
    time limit and (where `partitions` is given: `sinfo_partitions`) a partition that Slurm does not list are each one line
    naming the file, the key, the value and what is allowed."""
    from omegaconf import OmegaConf

    from .config import load_yaml

    path = cluster_path(name)
    raw = OmegaConf.to_container(load_yaml(path, "a mapping of " + ", ".join(RULES)), resolve=True)
    where = str(path)
    unknown = [k for k in raw if k not in RULES]
    if unknown:
        raise ConfigError(f"{where}: {unknown[0]}: not a cluster key; allowed are {', '.join(RULES)}")
    for key, value in raw.items():
        allowed, ok = RULES[key]
        if not ok(value):
            raise ConfigError(f"{where}: {key}={value!r}: allowed is {allowed}")
    for name in raw.get("sbatch", {}):
        if name.replace("_", "-") in SBATCH_SET:
            raise ConfigError(f"{where}: sbatch.{name}: set by {SBATCH_SET[name.replace('_', '-')]}, not here; allowed under sbatch are "
                              f"the options none of these sets ({', '.join(sorted(SBATCH_SET))})")
    kinds = {"setup": tuple, "sbatch": lambda v: tuple(v.items())}
    cluster = Cluster(source=where, **{k: kinds.get(k, lambda x: x)(v) for k, v in raw.items()})
    if cluster.signal_delay_s >= cluster.time_limit_min * 60:
        raise ConfigError(f"{where}: signal_delay_s={cluster.signal_delay_s}: allowed is a whole number of seconds from 10 below "
                          f"time_limit_min ({cluster.time_limit_min} min = {cluster.time_limit_min * 60} s)")
    if cluster.partition is not None and partitions is not None:
        listed = partitions()
        if cluster.partition not in listed:
            raise ConfigError(f"{where}: partition={cluster.partition!r}: not a partition of this cluster; allowed are "
                              f"{', '.join(listed) or '(sinfo lists none)'}, or null for Slurm's default")
    return cluster


SLURM_TIMEOUT_S = 10.0


class SlurmUnreachable(ConfigError):
    """Slurm's commands are missing, time out or fail: a refusal, except under --dry-run (the plan says it was not checked)."""


def _slurm_query(argv: list[str], what: str) -> str:
    """The output of a read-only Slurm command (sinfo, squeue); one line when Slurm cannot be reached."""
    try:
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=SLURM_TIMEOUT_S)
    except FileNotFoundError:
        raise SlurmUnreachable(f"--backend=slurm: {argv[0]} is not on PATH; run this on a Slurm login node (scripts/local_slurm.sh starts "
                          "a one-node Slurm on this machine)") from None
    except subprocess.TimeoutExpired:
        raise SlurmUnreachable(f"--backend=slurm: {argv[0]} did not answer within {SLURM_TIMEOUT_S:g} s ({what})") from None
    if proc.returncode != 0:
        said = (proc.stderr or proc.stdout).strip().splitlines()
        raise SlurmUnreachable(f"--backend=slurm: {' '.join(argv)} failed ({said[-1] if said else f'exit status {proc.returncode}'}; {what})")
    return proc.stdout


def sinfo_partitions() -> list[str]:
    """The partitions Slurm lists (sinfo), in its order."""
    out = _slurm_query(["sinfo", "-h", "-o", "%R"], "listing the partitions")
    return list(dict.fromkeys(line.strip() for line in out.splitlines() if line.strip()))


ACTIVE = {"PENDING", "RUNNING", "REQUEUED", "REQUEUE_HOLD", "REQUEUE_FED", "COMPLETING", "CONFIGURING", "SUSPENDED", "RESIZING",
          "SIGNALING", "STAGE_OUT", "RESV_DEL_HOLD", "SPECIAL_EXIT"}


def queue_states(array_job_ids: Iterable[str]) -> dict[str, tuple]:
    """{task job id (`123_4`): (state, restarts, reason)} of the arrays' tasks that Slurm still knows (MinJobAge keeps
    finished ones for a while; reason: why a pending one waits, e.g. Resources, Priority, JobHeldUser); {} when it knows
    none. Read-only: squeue."""
    arrays = [array_job_ids] if isinstance(array_job_ids, str) else list(array_job_ids)
    if not arrays:
        return {}
    try:
        proc = subprocess.run(["squeue", "-h", "-r", "--states=all", "-j", ",".join(arrays), "-O", "JobArrayID:|,State:|,RestartCnt:|,Reason:|"],
                              capture_output=True, text=True, timeout=SLURM_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired):
        return {}
    states = {}
    for line in proc.stdout.splitlines():
        parts = line.split("|")
        if len(parts) >= 3 and parts[0].strip():
            reason = parts[3].strip() if len(parts) > 3 else ""
            states[parts[0].strip()] = (parts[1].strip(), int(parts[2]) if parts[2].strip().isdigit() else 0, reason)
    return states


class Requeued(KeyboardInterrupt):
    """Slurm's signal (USR2: the time limit is near, or a preemption notice) while a trial trains: the job has been requeued
    through submitit; the trial records itself `interrupted` (as on SIGTERM) and resumes from its checkpoint in the next job.
    `preempted`: the signal came well before the time limit (submitit's own test, `SignalHandler.has_timed_out`), so this
    attempt is recorded `preempted` (`harness.run_meta.attempt_status`)."""

    def __init__(self, message: str, preempted: bool = False):
        super().__init__(message)
        self.preempted = preempted


def import_submitit():
    """submitit, imported without the `logging.config.dictConfig` that its import runs (submitit/core/logger.py).

    That call first closes every logging handler the process already has: a user's FileHandler stops writing, and
    absl's handler (bsuite and tensorboard bring absl) closes its own stream when that stream is not sys.stderr at the
    moment. Under pytest the stream absl bound was the capture file of its worker, so the first test that imported
    submitit inside `capsys` closed it, and every later test on that worker errored with "I/O operation on closed file"
    (seeds 2937572324 and 2608731989 of the shuffled suite). Instead, submitit's logger gets what that config would
    give it (SUBMITIT_LOG_LEVEL, default INFO; DEBUG and up to stdout, WARNING and up to stderr), through handlers that
    write to whatever sys.stdout and sys.stderr are when a record comes. Jobs are untouched: the variable is set only
    for the import, so a job's own submitit configures its fresh process as usual."""
    if "submitit" in sys.modules:
        return sys.modules["submitit"]
    variable = "SUBMITIT_LOG_LEVEL"
    wanted = os.environ.get(variable)
    level = (wanted or "INFO").upper()
    if level != "NOCONFIG" and not level.isdigit() and not isinstance(logging.getLevelName(level), int):
        raise ConfigError(f"{variable}={wanted!r}: not a logging level; allowed are DEBUG, INFO, WARNING, ERROR, CRITICAL, a whole "
                          "number, or NOCONFIG (submitit leaves logging alone)")
    os.environ[variable] = "NOCONFIG"
    try:
        import submitit
    finally:
        if wanted is None:
            os.environ.pop(variable, None)
        else:
            os.environ[variable] = wanted
    if level != "NOCONFIG":
        logger = logging.getLogger("submitit")
        logger.setLevel(int(level) if level.isdigit() else level)
        for name, floor in (("stderr", logging.WARNING), ("stdout", logging.DEBUG)):
            logger.addHandler(_StreamOfTheMoment(name, floor))
    return submitit


class _StreamOfTheMoment(logging.StreamHandler):
    """A logging handler that writes to `sys.<name>` as it is when each record comes, never to a stream bound earlier."""

    def __init__(self, name: str, level: int):
        self._stream_name = name
        super().__init__()
        self.setLevel(level)
        self.setFormatter(logging.Formatter("%(name)s %(levelname)s (%(asctime)s) - %(message)s"))

    @property
    def stream(self):
        return getattr(sys, self._stream_name)

    @stream.setter
    def stream(self, value) -> None:  # StreamHandler.__init__ and setStream set it; the stream is always the moment's
        pass


def _requeue_on_signal() -> None:
    """In a Slurm job: wrap submitit's handler of its signal (USR2) so that, after submitit has requeued the job, the trial
    in this process ends as on SIGTERM (`Requeued`, a KeyboardInterrupt: meta.json `interrupted`) instead of with
    submitit's `SystemExit` (which the trial would record as failed). SIGTERM is ignored from then on: the requeue sends
    one, and the trial is ending already."""
    submitit = import_submitit()

    sig = submitit.JobEnvironment._usr_sig()
    theirs = signal.getsignal(sig)
    if not callable(theirs):
        return

    def handler(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signum, signal.SIG_IGN)
        name = signal.Signals(signum).name
        timed_out = getattr(getattr(theirs, "__self__", None), "has_timed_out", lambda: True)()
        why = "its time limit is near" if timed_out else "it was preempted"
        try:
            theirs(signum, frame)  # Checkpointable.checkpoint, scontrol requeue (through submitit), then SystemExit
        except SystemExit:
            raise Requeued(f"{name}: the job was requeued ({why})", preempted=not timed_out) from None
        except Exception as e:  # noqa: BLE001 (submitit's UncompletedJobError: not requeued; the record says interrupted)
            raise Requeued(f"{name}: the job was not requeued ({why}; {type(e).__name__}: {e})", preempted=not timed_out) from None
        raise Requeued(f"{name}: the job is ending ({why})", preempted=not timed_out)

    signal.signal(sig, handler)


class SlurmTrialJob:
    """What runs in one array task: `fn(item)`. Checkpointable in submitit's sense (it has `checkpoint`, all that submitit
    asks of a `helpers.Checkpointable`): on Slurm's signal the next job calls it again with the same item, and the trial
    resumes from its own checkpoint. An interrupted trial ends the process without a result, so the client waits for the
    job's next attempt (or sees it leave the queue). Not a subclass of submitit's class, so that this module imports
    without submitit."""

    def __init__(self, fn: Callable):
        self.fn = fn

    def __call__(self, item):
        try:
            _requeue_on_signal()
            return self.fn(item)
        except KeyboardInterrupt as e:  # Requeued, or SIGTERM (requeue, preemption, cancel) as the trial's Terminated
            print(f"harness: {type(e).__name__}: {e}; this attempt ends here, the run resumes from its checkpoint when the job "
                  "runs again", file=sys.stderr, flush=True)
            sys.exit(143)

    def checkpoint(self, item):
        """Call this again, with the same item, in the requeued job (`helpers.Checkpointable.checkpoint`)."""
        return import_submitit().helpers.DelayedSubmission(self, item)


def _say(text: str) -> None:
    print(f"slurm: {text}", file=sys.stderr, flush=True)


LOAD_MARGIN = 2.0  # a trial's wall time against the probe's estimate: the long tier's varied about 2x under load (60-131 min)
START_S = 120.0  # a job's start-up before its trial trains (Python, torch, the env, a checkpoint to load), set aside in its time


class Slurm(Backend):
    name, reuses_workers, takes_cluster, owns_processes, runs_elsewhere = "slurm", False, True, False, True  # SIGTERM detaches
    install_hint = "pip install -e '.[slurm]'"
    poll_s = 2.0
    lost_after_s = 10.0  # a job that Slurm says ended, with no result file for this long, ended without one
    quiet_s = 600.0  # progress unchanged for this long (a slow queue): said again, with Slurm's reasons

    def describe(self) -> str:
        return ("slurm: one trial per Slurm array task (its own process), through submitit; settings from --cluster NAME|FILE.yaml "
                f"(harness/conf/cluster); a preempted or timed-out job is requeued and its trial resumes ({self.install_hint})")

    def check(self, args) -> str | None:
        """submitit installed, the cluster file's every key, its partition against sinfo. With --dry-run, a Slurm that cannot
        be reached (or no submitit) is no refusal: the plan is printed, saying that the cluster was not checked."""
        super().check(args)
        if getattr(args, "jobs", None) is not None:
            raise ConfigError(f"--jobs={args.jobs}: not with --backend slurm; the cluster file's array_parallelism sets how many "
                              "trials run at once")
        dry = bool(getattr(args, "dry_run", False))
        try:
            import_submitit()
        except ImportError:
            if not dry:
                raise ConfigError(f"--backend=slurm: needs submitit; {self.install_hint}") from None
            load_cluster(getattr(args, "cluster", None))
            return f"the cluster was not checked: submitit is not installed ({self.install_hint})"
        try:
            self.cluster(getattr(args, "cluster", None))
        except SlurmUnreachable as e:
            if not dry:
                raise
            load_cluster(getattr(args, "cluster", None))  # its keys and values are checked all the same
            return f"the cluster was not checked (its partition, that Slurm answers): {e}"
        return None

    def trial_overrides(self, args) -> list[str]:
        """device=cuda for every trial where the cluster file asks for GPUs; a device override of the user's then clashes."""
        extra = load_cluster(getattr(args, "cluster", None)).trial_overrides()
        mine = [o for o in getattr(args, "overrides", []) if o.split("=", 1)[0].lstrip("+~") == "device"]
        if extra and mine:
            raise ConfigError(f"{mine[0]}: set by --cluster (its gpus_per_node gives every trial device=cuda); leave it out, or use "
                              "a cluster file with gpus_per_node: 0 for CPU jobs")
        return extra

    def plan_lines(self, rows: list, cluster: str | None = None) -> list[str]:
        """The cost plan: jobs and array size, the time limit per job, core-h (and GPU-h), the wall time at K jobs at once."""
        settings = load_cluster(cluster)
        todo = [(s, sec) for s, sec in rows if sec > 0]
        if not todo:
            return ["slurm: nothing to submit (every trial is finished or a copy)"]
        spans = [_jobs_for(settings, s, sec / max(seconds_steps(s), 1), sec) for s, sec in todo]
        busy_h = sum(sec for _, sec in todo) / 3600
        cores_h = busy_h * settings.cpus_per_task
        lines = [_plan_header(settings, len(todo)),
                 f"  compute: ~{cores_h:,.2f} core-h estimated ({cores_h * LOAD_MARGIN:,.2f} core-h at {LOAD_MARGIN:g}x, the load margin)"
                 + (f", ~{busy_h * settings.gpus_per_node:,.2f} GPU-h" if settings.gpus_per_node else "")]
        longer = [n for n in spans if n > 1]
        lines.append(f"  {len(longer)} trial(s) longer than one job at {LOAD_MARGIN:g}x: each spans up to {max(longer)} jobs by checkpoint "
                     "and requeue" if longer else f"  every trial fits in one job at {LOAD_MARGIN:g}x its estimated time")
        longest = max(sec for _, sec in todo)
        for k in sorted({1, min(10, len(todo)), min(settings.array_parallelism, len(todo))}):
            wall = max(longest, sum(sec for _, sec in todo) / k)
            lines.append(f"  wall time at {k} concurrent job(s): ~{_hours(wall)} (~{_hours(wall * LOAD_MARGIN)} at {LOAD_MARGIN:g}x), plus "
                         "time in the queue")
        return lines

    def cluster(self, name: str | None) -> Cluster:
        """The checked settings of `--cluster`, its partition against what sinfo lists."""
        return load_cluster(name, sinfo_partitions)

    def check_trials(self, specs: list, jobs: int, cluster: str | None = None) -> None:
        """Each trial must fit in one job's memory (mem_gb of `--cluster`), and make progress in one job: its estimated time
        between checkpoints (the `--dry-run` estimator's probe, at LOAD_MARGIN times its pace) must fit in the job's time
        limit less the signal delay and START_S. A trial longer than one job spans several, by checkpoint and requeue
        (at most MAX_REQUEUES)."""
        if not specs:
            return
        settings = load_cluster(cluster)
        self._check_memory(specs, settings)
        from .estimate import estimate_seconds, seconds_left

        costs = estimate_seconds(specs)
        for s in specs:
            per_step = costs[(s.variant, s.env)]
            _jobs_for(settings, s, per_step, seconds_left(s, per_step))

    def _check_memory(self, specs: list, settings: Cluster) -> None:
        from . import config as harness_config
        from .envs import check_env_spaces

        def need(s) -> float:
            return sum(harness_config.memory_need(s.config["algo"], *check_env_spaces(s.config["env"]["id"])).values())

        largest = max(specs, key=need)
        gb = need(largest) / 2**30
        if gb > settings.mem_gb:
            raise ConfigError(f"{settings.source}: mem_gb={settings.mem_gb:g}: trial {largest.trial_id} needs about {gb:.1f} GB; "
                              f"allowed is mem_gb >= {math.ceil(gb * 1.25)} for these trials")

    def run(self, fn: Callable, items: Iterable, jobs: int = 0, scheduler: str | None = None, *, cluster: str | None = None,
            folder: str | Path | None = None, lost: Callable | None = None, key: Callable | None = None,
            busy: Callable | None = None, **kwargs) -> Iterator:
        """Submit one array task per item (`fn(item)` in each, requeued on Slurm's signal) and yield each result as its job
        finishes. A job that leaves the queue without a result (cancelled, failed outside Python, out of requeues) yields
        `lost(item, why)`, or raises when no `lost` is given. Progress (pending, running, done, requeued) is printed
        whenever it changes. `folder`: submitit's job files and logs (default: ./slurm), with `jobs.json` (`key(item)` ->
        its job) and `trials/<key>.out|.err`, links to each trial's job log.

        Re-attaching (`key`): an item whose recorded job Slurm still lists as pending or running is followed, not
        submitted again; `busy(item)` true (its run is trained by a live process elsewhere, by its lease) is followed by its
        record until that process ends, then yields `lost(item, ...)` (its record's status). Ctrl-C detaches (`Detached`):
        the jobs run on, and the same command re-attaches."""
        submitit = import_submitit()

        settings = self.cluster(cluster)
        items = list(items)
        if not items:
            return
        folder = Path(folder or "slurm").resolve()
        key = key or (lambda item: None)
        arrays = sorted({(v.get("job_id") or "").split("_")[0] for v in read_jobs(folder).values()} - {""})
        try:  # from here on, Ctrl-C detaches: what is submitted (recorded in jobs.json as it is) runs on
            attached, followed, fresh = _sort(items, folder, key, busy)
            jobs = [*attached, *_submit(submitit, settings, fn, fresh, folder, key)]
            arrays = sorted({job.job_id.split("_")[0] for job, _ in jobs})
            yield from self._follow(jobs, arrays, lost, followed, busy)
        except KeyboardInterrupt:  # Ctrl-C on the client detaches: the jobs run on
            listed = ",".join(arrays) or "none"
            _say(f"detached: job array(s) {listed} run on (squeue -j {listed}); rerun the same command to re-attach; "
                 f"python -m harness cancel {folder.parent} cancels them; each run's meta.json says how far it got")
            raise Detached(f"detached from Slurm job array(s) {listed}; they run on") from None

    def _follow(self, jobs: list, arrays: list[str], lost: Callable | None, followed: list, busy: Callable | None) -> Iterator:
        waiting = {job.job_id: (job, item) for job, item in jobs}
        ended_since: dict[str, float] = {}
        last, done, changed = None, 0, time.monotonic()
        while waiting or followed:
            states = queue_states(arrays)
            for row in self._ended(waiting, states, ended_since, lost):
                done += 1
                yield row
            for item in [x for x in followed if not busy(x)]:
                followed.remove(item)
                done += 1
                yield lost(item, "trained by another process, which has ended")
            counts = _counts(states, waiting, done, len(followed))
            said, changed = _progress(counts, last, changed, time.monotonic(), self.quiet_s, arrays)
            if said:
                _say(said)
            last = counts
            if waiting or followed:
                time.sleep(self.poll_s)

    def _ended(self, waiting: dict, states: dict, ended_since: dict, lost: Callable | None) -> Iterator:
        """The rows of the waiting jobs that have ended (removed from `waiting`): a job's result, or `lost(item, why)` for a
        job that Slurm no longer lists and that left no result within lost_after_s."""
        for job_id, (job, item) in list(waiting.items()):
            if job.paths.result_pickle.exists():  # done: read without submitit's sacct poll (job.done() is True now)
                del waiting[job_id]
                yield job.result()
                continue
            state = states.get(job_id, ("GONE", 0))[0]
            if state in ACTIVE:
                ended_since.pop(job_id, None)
            elif time.monotonic() - ended_since.setdefault(job_id, time.monotonic()) >= self.lost_after_s:
                del waiting[job_id]
                why = f"Slurm job {job_id} ended {state} without a result (log: {job.paths.stderr})"
                if lost is None:
                    raise RuntimeError(why)
                yield lost(item, why)


class Detached(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) on a Slurm client: the client stops following, its jobs run on; the same command re-attaches."""


JOBS_FILE = "jobs.json"  # in a Slurm job folder: {item key: {"job_id", "submitted", "stdout", "stderr"}}, every submission


def read_jobs(folder: Path) -> dict[str, dict]:
    """The jobs recorded in `folder/jobs.json` ({} where none); a broken file is one line naming it and the way out."""
    import json

    path = Path(folder) / JOBS_FILE
    try:
        text = path.read_text()
    except (FileNotFoundError, NotADirectoryError):
        return {}
    except OSError as e:
        raise ConfigError(f"{path}: unreadable ({e.strerror}); move it aside to submit every unfinished trial again") from None
    try:
        jobs = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: not valid JSON ({e.msg} at line {e.lineno}: cut or edited?); move it aside to submit every "
                          "unfinished trial again (check squeue first: a job still running there would train beside it)") from None
    if not isinstance(jobs, dict) or not all(isinstance(v, dict) and isinstance(v.get("job_id"), str) for v in jobs.values()):
        raise ConfigError(f"{path}: not a job record (expected {{key: {{job_id: ...}}}}); move it aside to submit every unfinished "
                          "trial again")
    return jobs


def _record_jobs(folder: Path, new: dict[str, dict]) -> None:
    """Add `new` to folder/jobs.json, under the folder's lock (one writer at a time)."""
    from .history import locked
    from .io import atomic_write_json

    folder.mkdir(parents=True, exist_ok=True)
    with locked(folder):
        atomic_write_json(folder / JOBS_FILE, {**read_jobs(folder), **new})


def _sort(items: list, folder: Path, key: Callable, busy: Callable | None) -> tuple[list, list, list]:
    """(jobs to re-attach to as (job, item), items to follow by their record, items to submit)."""
    submitit = import_submitit()

    recorded = read_jobs(folder)
    ids = {key(item): (recorded.get(key(item)) or {}).get("job_id") for item in items if key(item) is not None}
    states = queue_states(sorted({i.split("_")[0] for i in ids.values() if i}))
    attached, followed, fresh = [], [], []
    for item in items:
        job_id = ids.get(key(item))
        if job_id and states.get(job_id, ("GONE", 0))[0] in ACTIVE:
            attached.append((submitit.SlurmJob(folder=folder, job_id=job_id), item))
        elif busy is not None and busy(item):
            followed.append(item)
        else:
            fresh.append(item)
    if attached:
        _say(f"re-attached to {len(attached)} trial(s) whose jobs are still queued or running: "
             + ", ".join(sorted(j.job_id for j, _ in attached)))
    if followed:
        _say(f"{len(followed)} trial(s) are being trained by another live process (their run's lease): followed by their record, "
             "not submitted again")
    return attached, followed, fresh


def _submit(submitit, settings: Cluster, fn: Callable, items: list, folder: Path, key: Callable) -> list:
    """Submit `items` as one job array; record each job (jobs.json) and link its logs under folder/trials/<key>."""
    if not items:
        return []
    executor = submitit.SlurmExecutor(folder=folder, max_num_timeout=MAX_REQUEUES)
    executor.update_parameters(job_name="harness", **settings.executor_parameters())
    submitted = executor.map_array(SlurmTrialJob(fn), items)
    array_id = submitted[0].job_id.split("_")[0]
    stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    record = {}
    for job, item in zip(submitted, items):
        k = key(item)
        if k is None:
            continue
        record[k] = {"job_id": job.job_id, "submitted": stamp, "stdout": str(job.paths.stdout), "stderr": str(job.paths.stderr)}
        _link_logs(folder, k, job)
    if record:
        _record_jobs(folder, record)
    _say(f"submitted {len(items)} trial(s) as job array {array_id} ({settings.source}); logs in {folder}/trials/<trial>.out|.err; "
         f"cancel with: python -m harness cancel {folder.parent}")
    return list(zip(submitted, items))


def _link_logs(folder: Path, key: str, job) -> None:
    """folder/trials/<key>.out and .err: links to the trial's job logs (submitit names them by job id)."""
    base = folder / "trials" / key
    base.parent.mkdir(parents=True, exist_ok=True)
    for suffix, target in ((".out", job.paths.stdout), (".err", job.paths.stderr)):
        link = base.with_name(base.name + suffix)
        with contextlib.suppress(FileNotFoundError):
            link.unlink()
        link.symlink_to(target)


def cancel(folder: Path) -> list[str]:
    """Cancel, through submitit, every job recorded in folder/jobs.json that Slurm still lists as pending or running; the
    job ids cancelled. Their trials end as on SIGTERM: interrupted, resumable by the same command."""
    submitit = import_submitit()

    recorded = read_jobs(folder)
    ids = sorted({v["job_id"] for v in recorded.values()})
    states = queue_states(sorted({i.split("_")[0] for i in ids}))
    active = [i for i in ids if states.get(i, ("GONE", 0))[0] in ACTIVE]
    for job_id in active:
        submitit.SlurmJob(folder=folder, job_id=job_id).cancel(check=False)
    return active


def _progress(counts: str, last: str | None, changed: float, now: float, quiet_s: float, arrays: list[str]) -> tuple[str | None, float]:
    """(what to print, when progress last changed): the counts whenever they change; and, when they have not changed for
    `quiet_s` (a slow queue), once again every `quiet_s`, saying for how long and where to look."""
    if counts != last:
        return counts, now
    if now - changed >= quiet_s:
        return f"no change for {(now - changed) / 60:.0f} min: {counts}; squeue -j {','.join(arrays)} shows why", now
    return None, changed


def _counts(states: dict, waiting: dict, done: int, followed: int = 0) -> str:
    mine = [states.get(j, ("GONE", 0, "")) for j in waiting]
    waits = [s[2] for s in mine if s[0] == "PENDING"]
    running = sum(s[0] in ("RUNNING", "COMPLETING", "CONFIGURING") for s in mine)
    requeued = sum(1 for s in states.values() if s[1] > 0)
    why = ", ".join(f"{n} {r}" for r, n in Counter(w for w in waits if w and w != "None").most_common(3))
    elsewhere = f", {followed} followed" if followed else ""
    return f"{len(waits)} pending{f' ({why})' if why else ''}, {running} running, {done} done, {requeued} requeued{elsewhere}"


def _plan_header(settings: Cluster, jobs: int) -> str:
    gpus = f", {settings.gpus_per_node} GPU(s) each" if settings.gpus_per_node else ""
    where = f"partition {settings.partition}" if settings.partition else "Slurm's default partition"
    extra = "; sbatch " + " ".join(f"--{k}" if v is True else f"--{k}={v}" for k, v in settings.sbatch) if settings.sbatch else ""
    return (f"slurm plan ({settings.source}): {jobs} jobs, one job array of {jobs} tasks, at most {settings.array_parallelism} "
            f"running at once; time limit {settings.time_limit_min} min per job, {settings.cpus_per_task} CPU(s) and "
            f"{settings.mem_gb:g} GB each{gpus}; {where}{extra}")


def _hours(seconds: float) -> str:
    return f"{seconds / 60:.0f} min" if seconds < 3600 else f"{seconds / 3600:,.1f} h"


def seconds_steps(spec) -> int:
    """The steps a trial trains after its warm-up (what the estimator's per-step cost multiplies)."""
    return max(0, int(spec.config["total_steps"]) - int(spec.config["start_steps"]))


def _jobs_for(settings: Cluster, spec, per_step_s: float, seconds: float) -> int:
    """How many jobs the trial takes at LOAD_MARGIN times its estimated pace; refused in one line where one job cannot
    hold its checkpoint interval (it would be requeued for ever without progress) or it needs more than MAX_REQUEUES."""
    usable = settings.time_limit_min * 60 - settings.signal_delay_s - START_S
    interval = per_step_s * int(spec.config["checkpoint_every"]) * LOAD_MARGIN
    if interval >= usable:
        need = math.ceil((interval + settings.signal_delay_s + START_S) / 60 * 1.25)
        raise ConfigError(f"{settings.source}: time_limit_min={settings.time_limit_min}: trial {spec.trial_id} checkpoints every "
                          f"{int(spec.config['checkpoint_every']):,} steps, ~{interval / 60:.0f} min at {LOAD_MARGIN:g}x the probe's pace, "
                          f"more than one job holds after the signal delay and start-up ({max(usable, 0) / 60:.0f} min); allowed is "
                          f"time_limit_min >= {need} for these trials")
    jobs = max(1, math.ceil(seconds * LOAD_MARGIN / (usable - interval)))
    if jobs > MAX_REQUEUES:
        raise ConfigError(f"{settings.source}: time_limit_min={settings.time_limit_min}: trial {spec.trial_id} would take {jobs} jobs; "
                          f"allowed is at most {MAX_REQUEUES} (a longer time_limit_min)")
    return jobs


def lost_row(spec, why: str) -> dict:
    """A trial's result row when its job ended without a result: the status its meta.json says (interrupted, failed ...)."""
    from .rundir import read_meta
    from .status import INTERRUPTED, RUNNING, effective_status

    try:
        meta = read_meta(spec.run_dir) or {}
    except ConfigError:
        meta = {}
    status = effective_status(meta, spec.run_dir) if meta else INTERRUPTED
    return {"trial_id": spec.trial_id, "status": INTERRUPTED if status == RUNNING else status, "error": meta.get("error") or why,
            "seconds": 0.0, "trained": False}


BACKENDS: dict[str, Backend] = {b.name: b for b in (Loky(), Dask(), Slurm())}


def names() -> list[str]:
    return list(BACKENDS)


def get(name: str) -> Backend:
    """The backend of `--backend NAME`; one line naming the known ones."""
    try:
        return BACKENDS[name]
    except KeyError:
        raise ConfigError(f"--backend={name!r}: allowed are {', '.join(BACKENDS)}") from None


def help_text() -> str:
    """The lines --help shows for --backend: what each backend is, and what is true of its processes."""
    import textwrap

    return "\n".join(textwrap.fill(b.describe(), 118, initial_indent="  ", subsequent_indent="    ") for b in BACKENDS.values())


__all__ = ["BACKENDS", "DEFAULT", "Backend", "Cluster", "Dask", "Detached", "Loky", "Requeued", "Slurm", "cancel", "check_scheduler",
           "SlurmUnreachable", "cluster_names", "cluster_path", "get", "help_text", "load_cluster", "lost_row", "names", "queue_states", "read_jobs",
           "sinfo_partitions"]
