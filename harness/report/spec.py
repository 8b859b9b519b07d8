"""What a report kind renders from: `Spec` (the experiment's yaml and what the plan resolved for it), `Records` (the runs
as read, and what the header says of where it was made), and what it returns, `Rendered` (markdown and files)."""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd
from omegaconf import DictConfig

from ..runner import TrialSpec
from .header import Context


@dataclass(frozen=True)
class Spec:
    """One report: `name` (the experiment yaml that owns it), its `kind`, `title` and `output` (file name), the `budget`,
    the output folder as the command named it (`out`, for the paths a report quotes), its own yaml resolved
    (`experiment`: its claims, notes, texts), the experiments whose runs it shows (resolved, in order: a panels report's
    panels, else its own), their normalisation references (`conf/reference`, None where none is named), the budget's
    note, whether the budget asks when curves separate, and the targets whose commands in reproduce.json made its runs."""

    name: str
    kind: str
    title: str
    output: str
    budget: str
    out: str
    experiment: DictConfig
    experiments: dict[str, DictConfig]
    references: dict[str, DictConfig | None] = field(default_factory=dict)
    budget_note: str = ""
    separation: bool = False
    targets: tuple[str, ...] = ()


@dataclass(frozen=True)
class Records:
    """The runs a report counts, per experiment: their planned trials and `loader.load_trials`' frames (curves, trials);
    a runtime report's profiles (variant -> merged profile); and the gathered `header.Context`."""

    specs: dict[str, list[TrialSpec]]
    frames: dict[str, tuple[pd.DataFrame, pd.DataFrame]]
    context: Context
    profiles: dict[str, dict] | None = None

    def all_trials(self, names: list[str] | None = None) -> pd.DataFrame:
        frames = [self.frames[n][1] for n in (names or self.frames) if n in self.frames]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


@dataclass
class Rendered:
    """A report: its markdown and the files beside it ({path under the output folder: a matplotlib figure or text})."""

    markdown: str
    files: dict[str, object] = field(default_factory=dict)


def figure_alt(title: str) -> str:
    """A figure's alt text: the report title's part before its colon ("Fig. 2")."""
    return title.split(":")[0]
