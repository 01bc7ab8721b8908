# The token models' next run on the mix (after small_mix.yaml, --init-from its checkpoints): 3,000 + 2,000 steps
# at lr 1e-4 learnt 1 of the 52 new actions (lie-down; eval sources in models/default/MODEL_CARD.md, session 14),
# so a longer run at the from-scratch rate, sequences drawn by source weight (tokens' <split>_weights.json).
base: small_mix.yaml
train:
  max_steps: 10000
  lr_milestones: [8000]
  warmup_steps: 200
  lr: 2.0e-4
