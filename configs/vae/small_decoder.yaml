# Retrain the decoder of a trained small SR-VAE (--init-from) and keep every token: the encoder and the
# codebooks stay frozen, so the token transformers trained on its tokens still fit. How the bundled decoder was
# trained (models/default/MODEL_CARD.md): 2,500 steps from the session-3 SR-VAE with planted_foot_lambda 0 and
# max_steps 2500, lr_milestones [2000]; then this file as it stands, 3,500 steps from that.
base: small.yaml
train:
  frozen: [encoder, quantizer]
  max_steps: 3500
  lr_milestones: [3000]
  warmup_steps: 100
  lr: 1.0e-4
