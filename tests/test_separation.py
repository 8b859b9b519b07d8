"""The long report's "when do the curves separate?": per-step statistics and the separation step, on synthetic curves whose
answer is known by construction."""

import numpy as np
import pandas as pd
import pytest
import scipy.stats

from harness.report import separation

STEPS = list(range(0, 55_000, 5_000))


def curves(gap_at, seeds=5, rng_seed=0):
    """X and Y runs drawn from one distribution per step; at the steps in `gap_at`, X's runs are shifted up by 1,000
    (every X run above every Y run: the exact 5 v 5 two-sided p is 2 / C(10, 5) = 0.0079)."""
    rng = np.random.default_rng(rng_seed)
    rows = []
    for step in STEPS:
        for variant in ("X", "Y"):
            for seed in range(seeds):
                r = float(rng.normal(100.0, 10.0)) + (1000.0 if variant == "X" and step in gap_at else 0.0)
                rows.append({"env": "e", "variant": variant, "seed": seed, "step": step, "mean_return": r})
    return pd.DataFrame(rows)


def test_per_step_matches_scipy_and_the_pair_count():
    c = curves(gap_at={30_000})
    table = separation.per_step(c, "X", "Y", "e", reps=200)
    assert list(table.step) == STEPS
    for row in table.itertuples():
        a = c[(c.variant == "X") & (c.step == row.step)].mean_return.to_numpy()
        b = c[(c.variant == "Y") & (c.step == row.step)].mean_return.to_numpy()
        assert row.p == pytest.approx(scipy.stats.mannwhitneyu(a, b, alternative="two-sided", method="exact").pvalue)
        assert row.poi == pytest.approx(np.mean([[1.0 if u > v else 0.5 if u == v else 0.0 for v in b] for u in a]))
        assert row.poi_low <= row.poi <= row.poi_high
        assert row.iqm_x_low <= row.iqm_x <= row.iqm_x_high
    gap = table.set_index("step").loc[30_000]
    assert gap.p == pytest.approx(2 / 252) and gap.poi == 1.0


def test_separated_from_is_the_start_of_the_last_unbroken_run_of_significant_steps():
    # separated at 10k-20k, not at 25k, then again from 30k to the end: the answer is 30k, not 10k
    c = curves(gap_at={10_000, 15_000, 20_000, *range(30_000, 55_000, 5_000)})
    table = separation.per_step(c, "X", "Y", "e", reps=200)
    assert separation.separated_from(table) == (30_000, "X higher")
    assert [h[:2] for h in separation.significant_steps(table)] == [(s, "X higher") for s in (10_000, 15_000, 20_000, *range(30_000, 55_000, 5_000))]
    # the same curves read the other way round: Y lower, the same step
    assert separation.separated_from(separation.per_step(c, "Y", "X", "e", reps=200)) == (30_000, "Y higher")


def test_not_separated_when_the_last_step_is_not_significant(tmp_path):
    c = curves(gap_at={20_000, 25_000})
    table = separation.per_step(c, "X", "Y", "e", reps=200)
    assert separation.separated_from(table) == (None, None)
    assert separation.significant_steps(table) == [(20_000, "X higher", pytest.approx(2 / 252)), (25_000, "X higher", pytest.approx(2 / 252))]
    lines = separation.section(c, [("(1) X beats Y", "X", "Y")], ["e"], "fig2")[0]
    assert ("**not separated at the last evaluation (p <= 0.05 at steps 20,000 (X higher, p = 0.0079) and 25,000 (X higher, "
            f"p = 0.0079), uncorrected over {len(STEPS)} steps)**") in "\n".join(lines)
    lines = separation.section(curves(gap_at=set()), [("(1) X beats Y", "X", "Y")], ["e"], "fig2")[0]
    assert "**not separated at the last evaluation (no step with p <= 0.05)**" in "\n".join(lines)


def test_section_draws_one_figure_per_pair_and_names_a_pair_not_run(tmp_path):
    """The section returns its figures unsaved (the report writer saves them), one per pair that ran, each linked."""
    from harness.report.figures import save

    c = curves(gap_at=set(range(40_000, 55_000, 5_000)))
    lines, files = separation.section(c, [("(1) X beats Y", "X", "Y"), ("(2) Z beats Y", "Z", "Y")], ["e"], "fig2")
    text = "\n".join(lines)
    assert "**separated from step 40,000 on (X higher)**" in text
    assert "(2) Z beats Y: not run" in text and lines[-1] == ""  # the list ends: the report's next paragraph is not its last item
    (path,) = files
    assert path.startswith("figures/fig2_separation_e_") and f"]({path})" in text
    assert not (tmp_path / "figures").exists()  # drawn, not written
    assert save(files[path], tmp_path / path).stat().st_size > 1000


def test_holm_over_one_claim_says_claim_and_is_its_own_p():
    from harness.report import holm_lines

    (one,) = holm_lines({"(1)": 0.0317}, "this report tests exactly")
    assert one.startswith("- **Holm over the 1 claim this report tests exactly**") and "(1): p = 0.0317, Holm 0.0317 (survives)" in one
    (two,) = holm_lines({"(1)": 0.0317, "(2)": 0.04}, "this report tests exactly")
    assert "Holm over the 2 claims" in two and "(1): p = 0.0317, Holm 0.0634 (does not survive)" in two
