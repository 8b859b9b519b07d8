"""Plain-text notes about the algorithms that reports quote; imports nothing, so a report can cite them without torch."""

RECONSTRUCTION_NOTE = (
    "DBDDPG is a reconstruction: the original method section was not available. K DDPG "
    "actor-critic heads on shared first layers, each trained on its Bernoulli(p) bootstrap subset; critic "
    "confidence c = softmax(-(e / mean(e)) / T), e_k the EMA of head k's TD loss (our rule, scale-free: the same c "
    "under any reward scale); executed action argmax_k sum_j c_j Q_j(s, pi_k(s)) "
    "in training and evaluation (K x K critic evaluations per action)."
)
