# Tiny SR-VAE: for tests only (a training step takes milliseconds). Same architecture, toy sizes.
model:
  joint_dim: 16
  kgca_heads: 2
  kgca_head_dim: 8
  encoder_kgca_layers: 1
  decoder_stages: 1
  width: 32
  down_t: 2
  resnet_depth: 1
  code_dim: 16
  num_codes: 32
  num_quantizers: 3
  quantizer_dropout: 0.2
  velocity_lambda: 20.0
train:
  batch_size: 8
  window: 16
  max_steps: 20
  warmup_steps: 5
  log_every: 5
  val_every: 10
  val_batches: 1
  checkpoint_every: 10
  normalizer_windows: 32
