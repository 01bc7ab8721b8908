# Retrain the bundled small SR-VAE's decoder (--init-from its checkpoint) with a per-joint latent map
# (`per_joint_latent`, see SRVAEConfig): every token is kept, as in small_decoder.yaml, so the token
# transformers trained on them still fit. The new map starts at zero, so step 0 is the old decoder.
base: small_decoder.yaml
model:
  per_joint_latent: true
train:
  max_steps: 3000
  lr_milestones: [2500]
  warmup_steps: 100
  lr: 2.0e-4
