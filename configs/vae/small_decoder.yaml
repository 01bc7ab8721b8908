# Retrain the decoder of a trained small SR-VAE (--init-from) and keep every token: the encoder and the
# codebooks stay frozen, so the token transformers trained on its tokens still fit. How the bundled decoder was
# trained (models/default/MODEL_CARD.md), in two runs of this recipe: 2,500 steps from the session-3 SR-VAE
# (×0.1 from 2,000), then 3,500 more from that (×0.1 from 3,000, the values below).
base: small.yaml
train:
  frozen: [encoder, quantizer]
  max_steps: 3500
  lr_milestones: [3000]
  warmup_steps: 100
  lr: 1.0e-4
