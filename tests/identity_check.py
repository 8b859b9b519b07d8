"""Shows that a refactor left training bitwise unchanged: the same seeded short trial of every algorithm, trained once
with the code of a git ref and once with the working tree, must write byte-identical `evaluations.csv` and identical
`metrics.csv` values on every column both write (`time_s`, the wall clock, aside; a column only one side writes is
listed, not compared).

    python tests/identity_check.py <git-ref> [--take algorithms] [--steps 3000] [--start-steps 1000] [--only td3,ddpg]

The ref is checked out into a temporary `git worktree` (removed at the end); its trials run with it as the working
directory and first on `PYTHONPATH`, so they import that tree's `algorithms` and `harness`, not the editable install.
The other side is the working tree, or with `--take algorithms` a second worktree of the ref with only those paths
copied from the working tree: the change in those paths alone, whatever else is being edited meanwhile.
Pendulum at the ci budget with `start_steps < total_steps`: every trial takes `total_steps - start_steps` updates (the
script checks that the critic and the actor were updated). Exit 0 when every case is identical, 1 on any difference,
2 on bad input. Not a pytest module (no `test_` prefix): twelve short trials take minutes on one core.
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WALL_CLOCK = {"time_s"}  # differs between any two runs; everything else must not
CASES = {  # label: overrides of one trial
    "ddpg": ["algo=ddpg"],
    "td3": ["algo=td3"],
    "dbddpg K=5": ["algo=dbddpg", "algo.n_heads=5"],
    "multi_td3 N=10 beta=1e-6": ["algo=multi_td3", "algo.n_heads=10", "algo.beta=1.0e-6"],
    "multi_td3 N=2 beta=0": ["algo=multi_td3", "algo.n_heads=2", "algo.beta=0.0"],
    "multi_td3 N=1": ["algo=multi_td3", "algo.n_heads=1"],
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        print(f"error: {self.prog}: {message}; see {self.prog} --help", file=sys.stderr)
        sys.exit(2)


def _fail(key: str, value, what: str) -> None:
    print(f"error: {key}={value}: {what}", file=sys.stderr)
    sys.exit(2)


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)


def _env(tree: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(tree), "PYTHONHASHSEED": "0"}


def _check_imports(tree: Path) -> None:
    """The trials of `tree` must import `tree`'s packages (PYTHONPATH before the editable install)."""
    code = "import algorithms, harness; print(algorithms.__file__); print(harness.__file__)"
    out = subprocess.run([sys.executable, "-c", code], cwd=tree, env=_env(tree), capture_output=True, text=True, check=True).stdout
    for path in out.split():
        if not Path(path).resolve().is_relative_to(tree.resolve()):
            raise SystemExit(f"error: {path} imported instead of the copy in {tree}; the comparison would be meaningless")


def train(tree: Path, run_dir: Path, overrides: list[str], steps: int, start_steps: int) -> None:
    cmd = [sys.executable, "-m", "harness", "train", *overrides, "env=pendulum", "budget=ci", "seed=0", f"total_steps={steps}",
           f"start_steps={start_steps}", "progress=false", "threads=1", f"run_dir={run_dir}"]
    done = subprocess.run(cmd, cwd=tree, env=_env(tree), capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"error: training failed in {tree} ({' '.join(overrides)}), exit {done.returncode}:\n{done.stderr[-2000:]}")


def _rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def compare(old: Path, new: Path) -> dict:
    """Evaluations byte for byte; metrics cell by cell (as written: equal text is equal floats) on the shared columns."""
    eval_same = (old / "evaluations.csv").read_bytes() == (new / "evaluations.csv").read_bytes()
    (old_cols, old_rows), (new_cols, new_rows) = _rows(old / "metrics.csv"), _rows(new / "metrics.csv")
    shared = [c for c in old_cols if c in new_cols and c not in WALL_CLOCK]
    cells = sum(1 for a, b in zip(old_rows, new_rows) for c in shared if a[c] != b[c])
    updated = all(any(r.get(c) for r in new_rows) for c in ("critic_loss", "actor_loss"))
    return {"eval_rows": len(_rows(new / "evaluations.csv")[1]), "eval_same": eval_same, "rows": (len(old_rows), len(new_rows)),
            "shared": len(shared), "diff_cells": cells + abs(len(old_rows) - len(new_rows)) * len(shared), "updated": updated,
            "only_new": [c for c in new_cols if c not in old_cols], "only_old": [c for c in old_cols if c not in new_cols]}


def main(argv: list[str]) -> int:
    parser = _Parser(prog="python tests/identity_check.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("ref", help="the git ref to compare the working tree with, e.g. HEAD or the commit a refactor started from")
    parser.add_argument("--steps", type=int, default=3000, help="total_steps of each trial (default 3000)")
    parser.add_argument("--start-steps", type=int, default=1000, help="random warm-up steps before the first update (default 1000)")
    parser.add_argument("--take", default="", help="comma-separated paths: the new side is the ref with only these taken from the working tree")
    parser.add_argument("--only", default=",".join(CASES), help=f"comma-separated cases (default all: {', '.join(CASES)})")
    args = parser.parse_args(argv)
    sha = _git("rev-parse", "--verify", "--quiet", f"{args.ref}^{{commit}}").stdout.strip()
    if not sha:
        _fail("ref", args.ref, "not a commit of this repository; allowed is any git ref, e.g. HEAD~1")
    if not 0 <= args.start_steps < args.steps:
        _fail("--start-steps", args.start_steps, f"no update would be taken; allowed is 0 <= start-steps < steps={args.steps}")
    only = [c.strip() for c in args.only.split(",") if c.strip()]
    if not only or any(c not in CASES for c in only):
        _fail("--only", args.only, f"allowed are comma-separated names among {', '.join(CASES)}")
    take = [t.strip().rstrip("/") for t in args.take.split(",") if t.strip()]
    for t in take:
        if Path(t).is_absolute() or ".." in Path(t).parts or not (ROOT / t).exists():
            _fail("--take", t, "not a path inside the working tree; allowed are relative paths such as algorithms")

    tmp = Path(tempfile.mkdtemp(prefix="identity_check_"))
    tree, new_tree = tmp / "tree", (tmp / "taken" if take else ROOT)
    trees = [tree, new_tree] if take else [tree]
    try:
        for t in trees:
            added = _git("worktree", "add", "--detach", str(t), sha)
            if added.returncode != 0:
                raise SystemExit(f"error: git worktree add failed: {added.stderr.strip()}")
        for t in take:
            shutil.rmtree(new_tree / t, ignore_errors=True)
            if (ROOT / t).is_dir():
                shutil.copytree(ROOT / t, new_tree / t, ignore=shutil.ignore_patterns("__pycache__"))
            else:
                shutil.copy2(ROOT / t, new_tree / t)
        _check_imports(tree)
        _check_imports(new_tree)
        results = {}
        for label in only:
            slug = label.replace(" ", "_").replace("=", "")
            for side, code in (("old", tree), ("new", new_tree)):
                train(code, tmp / side / slug, CASES[label], args.steps, args.start_steps)
            results[label] = compare(tmp / "old" / slug, tmp / "new" / slug)
            print(f"  trained {label}", file=sys.stderr, flush=True)
    finally:
        for t in trees:
            _git("worktree", "remove", "--force", str(t))
        shutil.rmtree(tmp, ignore_errors=True)

    new_side = f"{sha[:12]} with {', '.join(take)} from the working tree" if take else "the working tree"
    print(f"{sha[:12]} (old) against {new_side} (new): pendulum, ci budget, seed 0, {args.steps} steps, {args.start_steps} warm-up")
    print(f"{'case':<26} {'evaluations.csv':<22} {'metrics rows':<13} {'shared cols':<12} {'differing':<10} columns only in new / old")
    ok = True
    for label, r in results.items():
        same = r["eval_same"] and r["diff_cells"] == 0 and r["updated"]
        ok &= same
        eval_txt = f"{'identical' if r['eval_same'] else 'DIFFERENT'} ({r['eval_rows']} rows)"
        rows = f"{r['rows'][0]}/{r['rows'][1]}"
        extra = f"{', '.join(r['only_new']) or '-'} / {', '.join(r['only_old']) or '-'}" + ("" if r["updated"] else "  NO UPDATES")
        print(f"{label:<26} {eval_txt:<22} {rows:<13} {r['shared']:<12} {r['diff_cells']:<10} {extra}")
    print("bitwise identical" if ok else "DIFFERENCES FOUND")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
