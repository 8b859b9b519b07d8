"""The `scaling` report's figures: episodes to solve against the scale, Kaplan-Meier curves per env, head spread per env.
Each takes the frames `scaling_data` computed and returns a matplotlib figure; nothing here estimates anything."""

from __future__ import annotations

import numpy as np
import pandas as pd

from . import survival
from .figures import pyplot


def _colours(variants: list[str]) -> dict[str, tuple]:
    cmap = pyplot().get_cmap("tab10")
    return {v: cmap(i % 10) for i, v in enumerate(variants)}


def scaling_plot(runs: pd.DataFrame, table: pd.DataFrame, variants: list[str], scale_name: str, base: float, title: str):
    """Per variant, each run's episodes to solve at each scale (filled: solved; open at the top: not solved within the
    budget, drawn at it), the Kaplan-Meier median as a line; and random actions' expected episodes to the first success."""
    fig, ax = pyplot().subplots(figsize=(10.5, 4.8))
    colours, k = _colours(variants), len(variants)
    for i, variant in enumerate(variants):
        g = runs[runs.variant == variant]
        shift = (i - (k - 1) / 2) * 0.12
        ax.scatter(g.scale[g.solved] + shift, g.time[g.solved], s=14, color=colours[variant], alpha=0.8)
        ax.scatter(g.scale[~g.solved] + shift, g.time[~g.solved], s=22, marker="^", facecolors="none", edgecolors=colours[variant])
        t = table[table.variant == variant].sort_values("scale")
        ax.plot(t.scale, t.km_median.astype(float), "-o", color=colours[variant], lw=1.6, ms=4,
                label=f"{variant} (line: median; ^: not solved)")
    scales = np.array(sorted(set(runs.scale))) if len(runs) else np.array([1.0])
    grid = np.linspace(scales.min() - 0.5, scales.max() + 0.5, 50)
    ax.plot(grid, base ** -grid, "k--", lw=1, label=f"random actions: {1 / base:g}^{scale_name.split()[-1]} episodes to a first success")
    budget = float(runs.episodes.max()) if len(runs) else 1.0
    ax.axhline(budget, color="grey", lw=0.8, ls=":", label=f"budget ({budget:g} episodes)")
    ax.set_xlim(grid[0], grid[-1])
    ax.set_ylim(0.8, max(budget, float(base ** -grid[-1])) * 1.5)
    ax.set_yscale("log")
    ax.set_xlabel(scale_name)
    ax.set_ylabel("episodes to solve (log scale)")
    ax.set_title(title, fontsize=10)
    ax.set_xticks(scales)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)  # beside the axes: it hides no run
    fig.tight_layout()
    return fig


def km_plot(runs: pd.DataFrame, variants: list[str], envs: list[str], labels: dict[str, str]):
    """One panel per env: each variant's Kaplan-Meier curve, the fraction of its runs not yet solved after t episodes."""
    fig, axes = pyplot().subplots(1, max(1, len(envs)), figsize=(3.2 * max(1, len(envs)), 3.2), squeeze=False, sharey=True)
    colours = _colours(variants)
    for ax, env in zip(axes[0], envs):
        for variant in variants:
            g = runs[(runs.env == env) & (runs.variant == variant)]
            if not len(g):
                continue
            t, s = survival.kaplan_meier(g.time.to_numpy(), g.solved.to_numpy())
            end = float(g.time.max())
            ax.step(np.append(t, end), np.append(s, s[-1]), where="post", color=colours[variant], label=variant)
        ax.set_title(labels.get(env, env), fontsize=9)
        ax.set_xlabel("episodes")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("runs not yet solved")
    handles, names = next(((h, n) for h, n in (ax.get_legend_handles_labels() for ax in axes[0]) if h), ([], []))
    if handles:
        axes[0][0].legend(handles, names, fontsize=6, loc="lower left")
    fig.tight_layout()
    return fig


def head_spread_plot(table: pd.DataFrame, variants: list[str], scale_name: str):
    """Per variant that logs it, the mean head spread over its runs at each scale."""
    fig, ax = pyplot().subplots(figsize=(5.5, 3.4))
    colours = _colours(variants)
    for variant in variants:
        t = table[(table.variant == variant) & table.head_spread.notna()].sort_values("scale")
        if len(t):
            ax.plot(t.scale, t.head_spread, "-o", color=colours[variant], label=variant)
    ax.set_xlabel(scale_name)
    ax.set_ylabel("mean head spread in training")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
