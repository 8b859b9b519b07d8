# Fig. 3: Multi-TD3's degree of bootstrapping N (left panel) and potential penalty beta (right panel), one report with
# one claims check and one Holm family over both. Its trials are its panels' (fig3_n.yaml, fig3_beta.yaml).
name: fig3
title: "Fig. 3: degree of bootstrapping N and potential penalty beta ({envs})"   # {envs}: the envs the panels ran on
report: panels                 # the report kind: harness/report/ablation.py
output: fig3                   # fig3.md, figures/fig3*.png
in_all: true
panels: [fig3_n, fig3_beta]    # one section each, in this order
notes:
  - {algo: dbddpg, text: "DBDDPG: ${algo_note:RECONSTRUCTION_NOTE}"}
claims_intro: >-
  On the Fig. 3 metric (one env), {exact_rule} Claim (5) needs the best beta to beat both ends of the grid: its p is the
  larger of the two (an intersection-union test).
claims:                        # metric last5_return: the mean of a run's last five evaluations
  - {id: "4", text: return grows with N, test: rank, metric: last5_return, panel: fig3_n,
     a: {end: largest}, b: {end: smallest}, direction: greater, separation: true}   # the ends of fig3_n's axis (N)
  - {id: "5", text: beta has an interior optimum, test: interior_optimum, metric: last5_return, panel: fig3_beta}
