# The SR-VAE's next run on the mix (--init-from the small_mix.yaml run): after it, the served reconstruction of
# the new corpora's train clips was recognised for 19 of 54 actions (the shipped SR-VAE: 6), so the decoder, not
# the token models, is the first limit (model card, session 14). Longer, at the from-scratch rate.
base: small_mix.yaml
train:
  max_steps: 10000
  lr_milestones: [8500]
  warmup_steps: 200
  lr: 2.0e-4
