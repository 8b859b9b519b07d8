"""Matplotlib figures of the reports (Agg backend: no display needed). Each function draws and returns its figure; the
report writer (`harness.report.writer`) saves it, so a renderer draws without touching the disk."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..io import atomic_write
from .stats import bootstrap_ci


def pyplot():
    """matplotlib.pyplot on the Agg backend (files, no display), imported at the first figure drawn: at the top of this
    module its import was half a second of the start of every command, most of which draw nothing (a dry run, an error)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def __getattr__(name: str):
    """`figures.plt`, as before pyplot was imported lazily (a report plugin may still import it by that name)."""
    if name == "plt":
        return pyplot()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def save(fig, path: Path) -> Path:
    """Write `fig` as a PNG atomically (a reader never sees half a figure) and close it."""
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight"))
    pyplot().close(fig)
    return path


def curves(df: pd.DataFrame, envs: list[str], title: str, references: dict | None = None):
    """Per env: mean return over trials with a 95% bootstrap CI band; the best trial (by final return) dashed.
    `references`: {label: {env: return}} drawn as dotted horizontal lines (outside results, e.g. RL Zoo at 1M steps)."""
    fig, axes = pyplot().subplots(1, len(envs), figsize=(4.6 * len(envs), 3.6), squeeze=False)
    variants = list(dict.fromkeys(df["variant"])) if len(df) else []
    colors = {v: f"C{i}" for i, v in enumerate(variants)}
    for ax, env in zip(axes[0], envs):
        sub = df[df.env == env]
        for variant in variants:
            g = sub[sub.variant == variant]
            if g.empty:
                continue
            wide = g.pivot_table(index="step", columns="seed", values="mean_return")
            mean = wide.mean(1)
            ci = np.array([bootstrap_ci(row.dropna().to_numpy()) for _, row in wide.iterrows()])
            ax.plot(mean.index, mean.values, color=colors[variant], label=f"{variant} (n={wide.shape[1]})")
            if np.isfinite(ci).any():
                ax.fill_between(mean.index, ci[:, 0], ci[:, 1], color=colors[variant], alpha=0.2, linewidth=0)
            best_seed = wide.ffill().iloc[-1].idxmax()
            ax.plot(wide.index, wide[best_seed].values, color=colors[variant], linestyle="--", linewidth=0.8)
        for k, (label, by_env) in enumerate((references or {}).items()):
            if env in by_env:
                ax.axhline(by_env[env], color=f"C{7 + k}", linestyle=":", linewidth=1.2, label=label)
        ax.set_title(env)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("evaluation return")
        ax.grid(alpha=0.3)
    if variants:
        axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    return fig


def performance_profiles(profiles: dict, title: str, axis: str = "0 = untrained, 1 = RL Zoo TD3 at 1M steps"):
    """Fraction of runs with normalised score > tau, with 95% stratified-bootstrap bands (Agarwal et al. 2021, Fig. 5)."""
    fig, ax = pyplot().subplots(figsize=(5.5, 3.8))
    for i, (variant, prof) in enumerate(profiles.items()):
        ax.plot(prof.taus, prof.values, color=f"C{i}", label=variant)
        ax.fill_between(prof.taus, prof.low, prof.high, color=f"C{i}", alpha=0.15, linewidth=0)
    ax.set_xlabel(f"normalised score tau ({axis})")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=10)
    return fig


def grid_curve(summary: pd.DataFrame, key: str, title: str, mark: dict | None = None):
    """Objective against a grid's value (`summary[key]`) on a symmetric-log axis (so that 0 has a place); `mark`: a value
    to draw dotted, {value, label}."""
    fig, ax = pyplot().subplots(figsize=(5.5, 3.6))
    s = summary.dropna(subset=["mean"])
    positive = s[key][s[key] > 0]
    linthresh = float(positive.min()) / 10 if len(positive) else 1e-9
    yerr = np.array([s["mean"] - s.ci_low, s.ci_high - s["mean"]])
    ax.errorbar(s[key], s["mean"], yerr=np.where(np.isfinite(yerr), yerr, 0), marker="o", capsize=3)
    ax.set_xscale("symlog", linthresh=linthresh)
    if mark:
        ax.axvline(float(mark["value"]), color="gray", linestyle=":", label=str(mark["label"]))
    ax.set_xlabel(f"{key} (symlog axis; 0 at the left)")
    ax.set_ylabel("mean of last 5 evaluations")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    if mark:
        ax.legend(fontsize=8)
    return fig


def timing_bars(results: dict, order: list[str], ref: str, paper_train: dict, paper_infer: dict):
    """Normalised training and inference time, ours beside the paper's."""
    fig, axes = pyplot().subplots(1, 2, figsize=(10, 3.6))
    names = [v for v in order if v in results]
    x = np.arange(len(names))
    for ax, key, paper, label in ((axes[0], "training_ms", paper_train, "training"), (axes[1], "inference_ms", paper_infer, "inference")):
        base = results[ref][key]["mean"] if ref in results else np.nan
        ours = [results[v][key]["mean"] / base for v in names]
        theirs = [paper.get(v, np.nan) for v in names]
        ax.bar(x - 0.2, ours, 0.4, label="this harness")
        ax.bar(x + 0.2, theirs, 0.4, label="paper")
        ax.set_xticks(x, names, rotation=20, fontsize=7)
        ax.set_ylabel(f"{label} time / {ref}")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Table 1: normalised time per training iteration and per action", fontsize=10)
    return fig
