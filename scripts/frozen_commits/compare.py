"""Compare the frozen-commit check's runs: evaluations.csv bytes, metrics.csv without its wall-clock column, agent.pt tensors."""

from pathlib import Path

import pandas as pd
import torch

root = Path("/work/fzcheck")


def flat(x, p=""):
    if isinstance(x, dict):
        for k, v in x.items():
            yield from flat(v, f"{p}.{k}")
    elif isinstance(x, list | tuple):
        for i, v in enumerate(x):
            yield from flat(v, f"{p}[{i}]")
    else:
        yield p, x


for algo in ("multi_td3", "ddpg", "td3"):
    a, b = root / "a" / algo, root / "b" / algo
    if not (a / "meta.json").exists() or not (b / "meta.json").exists():
        print(algo, "not finished")
        continue
    ev = (a / "evaluations.csv").read_bytes() == (b / "evaluations.csv").read_bytes()
    ma, mb = (pd.read_csv(d / "metrics.csv").drop(columns=["time_s"]) for d in (a, b))
    me = ma.equals(mb)
    ta, tb = (torch.load(d / "agent.pt", map_location="cpu", weights_only=False) for d in (a, b))
    fa, fb = dict(flat(ta)), dict(flat(tb))
    same_keys = fa.keys() == fb.keys()
    diff = [k for k in fa if k in fb and isinstance(fa[k], torch.Tensor) and not torch.equal(fa[k], fb[k])]
    rows = len(pd.read_csv(a / "evaluations.csv"))
    print(f"{algo}: evaluations.csv identical={ev} ({rows} rows), metrics.csv (less time_s) identical={me} ({len(ma)} rows, "
          f"last critic_loss {ma.critic_loss.iloc[-1]!r}), agent.pt keys same={same_keys} tensors differing={len(diff)} {diff[:3]}")
