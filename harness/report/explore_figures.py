"""The explore report's figures: where the training data lies (heatmaps), first success in training (1 - Kaplan-Meier),
and the heads' spread. Each draws and returns its figure; the report writer saves it."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..status import FINISHED
from .figures import pyplot as _plt  # the reports' pyplot, on the Agg backend, imported at the first figure
from .stats import bootstrap_ci, kaplan_meier

VARIABLE_NAMES = {"MountainCarContinuous": ("position", "velocity")}


def heatmaps(visits: dict[str, dict], variants: list[str], env_id: str, goal: float | None = None):
    """One panel per variant of its summed visits; `goal`: a position to mark (dashed), if the env has one."""
    from matplotlib.colors import LogNorm

    plt = _plt()
    shown = [v for v in variants if v in visits]
    fig, axes = plt.subplots(1, max(1, len(shown)), figsize=(3.3 * max(1, len(shown)), 3.2), squeeze=False, sharey=True)
    xname, yname = next((v for k, v in VARIABLE_NAMES.items() if env_id.startswith(k)), ("obs[0]", "obs[1]"))
    vmax = max([int(visits[v]["counts"].max()) for v in shown] + [1])
    image = None
    for ax, variant in zip(axes[0], shown):
        v = visits[variant]
        counts = np.ma.masked_equal(v["counts"].T.astype(float), 0)  # rows: dim 1 (velocity); unvisited bins blank
        image = ax.imshow(counts, origin="lower", aspect="auto", norm=LogNorm(vmin=1, vmax=max(vmax, 2)), cmap="viridis",
                          extent=[v["x_edges"][0], v["x_edges"][-1], v["y_edges"][0], v["y_edges"][-1]])
        if goal is not None:
            ax.axvline(goal, color="red", linestyle="--", linewidth=0.8)
        ax.set_title(f"{variant}\n({v['seeds']} seed(s), {int(v['counts'].sum()):,} transitions)", fontsize=7)
        ax.set_xlabel(xname)
    axes[0][0].set_ylabel(yname)
    if image is not None:
        fig.colorbar(image, ax=list(axes[0]), shrink=0.8, label="transitions in the replay buffer (log scale)")
    fig.suptitle("Where the training data lies (replay buffer, summed over seeds; dashed: the goal)", fontsize=9, y=1.08)
    return fig


def first_success_plot(trials: pd.DataFrame, variants: list[str]):
    """Per variant: the fraction of seeds that have reached the goal in training by each step (1 - Kaplan-Meier), with
    the censored seeds marked at the step where their runs ended."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for i, variant in enumerate(variants):
        g = trials[(trials.variant == variant) & (trials.status == FINISHED) & trials.training_known]
        if g.empty:
            continue
        times = [float(t) if r else float(T) for t, r, T in zip(g.first_success_step, g.reached_in_training, g.total_steps)]
        t, s = kaplan_meier(times, list(g.reached_in_training))
        steps, reached = t[1:], 1.0 - s[1:]  # the event times, and the fraction of seeds at the goal by each
        end = float(g.total_steps.max())
        xs = np.concatenate([[0.0], steps, [end]])
        ys = np.concatenate([[0.0], reached, [reached[-1] if len(reached) else 0.0]])
        ax.step(xs, ys, where="post", color=f"C{i}", label=f"{variant} ({int(g.reached_in_training.sum())} of {len(g)})")
        censored = g[~g.reached_in_training]
        if len(censored):
            ax.plot(censored.total_steps.astype(float), [ys[-1]] * len(censored), "|", color=f"C{i}", markersize=12, markeredgewidth=1.5)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("fraction of seeds that reached the goal in training")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("First success in training (1 - Kaplan-Meier; |: seeds censored at the end of their run)", fontsize=9)
    return fig


def head_spread_plot(spread: pd.DataFrame, variants: list[str]):
    """Per variant that logs it: head_spread over training, mean over seeds with a 95% bootstrap CI band (colours as in the
    other figures: the variant's place in `variants`)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for variant, g in spread.groupby("variant", sort=False):
        i = variants.index(variant) if variant in variants else len(variants)
        wide = g.pivot_table(index="step", columns="seed", values="head_spread")
        mean = wide.mean(1)
        ci = np.array([bootstrap_ci(row.dropna().to_numpy()) for _, row in wide.iterrows()])
        ax.plot(mean.index, mean.values, color=f"C{i}", label=f"{variant} (n={wide.shape[1]})")
        if np.isfinite(ci).any():
            ax.fill_between(mean.index, ci[:, 0], ci[:, 1], color=f"C{i}", alpha=0.2, linewidth=0)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("mean pairwise L2 distance of the heads' actions")
    ax.grid(alpha=0.3)
    if len(spread):
        ax.legend(fontsize=7)
    ax.set_title("Head spread on the training minibatch (mean over seeds, 95% bootstrap CI)", fontsize=9)
    return fig


# --- the report ---------------------------------------------------------------------------------------
