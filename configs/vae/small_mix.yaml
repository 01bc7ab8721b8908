# Continue the bundled small SR-VAE (--init-from models/default/vae) on the five-corpus mix
# (configs/data/mix.yaml): encoder, codebooks and decoder all train, so the new actions (cartwheels, kicks,
# lying down, ...) get codes of their own. The normaliser comes with the init-from weights, so step 0 is the
# bundled model; the token transformers are then retrained (--init-from) on the new tokens.
base: small_decoder_joint.yaml
train:
  frozen: []
  max_steps: 3000
  lr_milestones: [2500]
  warmup_steps: 100
  lr: 1.0e-4
