"""The Slurm backend's overhead per trial against loky's, at the smoke budget (`nox -s bench_slurm`).

Runs `python -m harness reproduce fig2 --budget smoke` twice into fresh folders, once with `--backend loky --jobs 2` and
once with `--backend slurm` (the cluster `scripts/local_slurm.sh` starts, or the one this host submits to), and prints,
per backend: the whole command's wall time, and for each trial the time from its submission to its start (loky: from the
command's reproduce.json entry, written once its plan is checked, to the trial's first attempt; slurm: from the job's
record in <out>/slurm/jobs.json to the attempt; whole seconds, as both are recorded) and its training wall time (meta.json). Both runs' evaluations.csv are compared byte
for byte. Every figure is read from what the two commands recorded; nothing is estimated.

    python scripts/bench_slurm.py [--keep DIR] [extra key=value overrides for every trial]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SMALL = ["algo.hidden=[32,32]", "algo.buffer_size=5000", "eval_episodes=1"]


def _time(text: str) -> float:
    return datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()


def run(backend: str, out: Path, overrides: list[str]) -> dict:
    extra = ["--jobs", "2"] if backend == "loky" else []
    cmd = [sys.executable, "-m", "harness", "reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--backend", backend,
           *extra, *overrides]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{backend}: exit {proc.returncode}\n{proc.stdout}{proc.stderr}")
    jobs = json.loads((out / "slurm" / "jobs.json").read_text()) if backend == "slurm" else {}
    (entry,) = json.loads((out / "reproduce.json").read_text())["history"]
    started = _time(entry["started"])  # training begins: the plan is built and checked
    trials = {}
    for meta_path in sorted((out / "runs").rglob("meta.json")):
        trial = meta_path.parent.relative_to(out / "runs").as_posix()
        meta = json.loads(meta_path.read_text())
        begun = _time(meta["attempts"][0]["started"])
        submitted = _time(jobs[trial]["submitted"]) if trial in jobs else started
        trials[trial] = {"to_start_s": begun - submitted, "train_s": meta["wall_time_s"],
                         "evaluations": (meta_path.parent / "evaluations.csv").read_bytes()}
    return {"wall_s": wall, "trials": trials}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", default=None, help="write the two output folders here (default: a temporary folder, removed)")
    parser.add_argument("overrides", nargs="*", help=f"overrides for every trial (default: {' '.join(SMALL)})")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep or tmp)
        ran = {b: run(b, root / b, args.overrides or SMALL) for b in ("loky", "slurm")}
    print("| backend | whole command | trials | submit to start, median (max) | training, median |")
    print("|---|---|---|---|---|")
    for backend, r in ran.items():
        starts = [t["to_start_s"] for t in r["trials"].values()]
        trains = [t["train_s"] for t in r["trials"].values()]
        print(f"| {backend} | {r['wall_s']:.1f} s | {len(starts)} | {statistics.median(starts):.0f} s ({max(starts):.0f} s) | "
              f"{statistics.median(trains):.1f} s |")
    same = ran["loky"]["trials"].keys() == ran["slurm"]["trials"].keys() and all(
        ran["loky"]["trials"][k]["evaluations"] == ran["slurm"]["trials"][k]["evaluations"] for k in ran["loky"]["trials"])
    print(f"slurm over loky, whole command: {ran['slurm']['wall_s'] - ran['loky']['wall_s']:+.1f} s "
          f"({ran['slurm']['wall_s'] / ran['loky']['wall_s']:.2f}x); evaluations.csv byte-identical: {same}")
    print(f"(commit {subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO, capture_output=True, text=True).stdout.strip()}, "
          f"load average {' '.join(f'{x:.1f}' for x in __import__('os').getloadavg())})")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
