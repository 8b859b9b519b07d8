"""Small edges of the reports (issue 34): what a report says of a record it cannot believe or cannot find."""

from __future__ import annotations

import pandas as pd

from harness.report import runtime, sections


def test_a_divergence_flag_on_an_altered_run_is_not_listed_as_a_divergence():
    flag = {"step": 1000, "q_mean": -4.0e11, "bound": 1.0e3}
    altered = pd.DataFrame([{"run_dir": "runs/a", "status": "altered", "diverged": flag}])
    assert sections.diverged_section(altered).startswith("No run was flagged as diverged")
    counted = altered.assign(status="finished")
    assert not sections.diverged_section(counted).startswith("No run was flagged as diverged")  # the same flag, believed


def test_a_deleted_profile_reads_as_missing_not_failed():
    assert runtime._row("TD3", {}, None, (1.0, 1.0)) == "| TD3 | missing | | | | | |"
