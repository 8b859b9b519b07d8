# DBDDPG (a reconstruction, docs/method.md#dbddpg): DDPG's set A with K bootstrapped actor-critic heads.
defaults:
  - ddpg
  - _self_
name: dbddpg
n_heads: 5                    # K
mask_prob: 0.5                # p
shared_layers: 1              # shared state layer of actor and critic (512)
confidence_rule: relative    # relative: e / mean(e) (scale-free); absolute: softmax(-e / T), the earlier rule (runs before 636a325)
confidence_temperature: 1.0   # T in c = softmax(-(e / mean(e)) / T): e relative to the heads' mean, so scale-free; our rule (docs/method.md#confidence-rule-ours)
confidence_ema: 0.01          # EMA rate of each head's TD loss e_k
