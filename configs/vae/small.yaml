# Small SR-VAE: the bundled default, sized to train on 2 CPU cores in about an hour (see README/issue 3 for
# the measured speed). Same architecture as paper.yaml at a quarter of the widths; 6 × 512 codes kept so the
# token transformers see the paper's vocabulary and depth. Warm-up is shortened to fit the step budget.
model:
  joint_dim: 32
  kgca_heads: 2
  kgca_head_dim: 16
  encoder_kgca_layers: 1
  decoder_stages: 2
  width: 128
  down_t: 2
  resnet_depth: 2
  code_dim: 128
  num_codes: 512
  num_quantizers: 6
  quantizer_dropout: 0.2
  ema_decay: 0.99
  commit_beta: 0.02
  position_lambda: 2.0
  velocity_lambda: 20.0  # not in the paper: see sr_vae_loss (per-frame displacement error was ~ the signal)
  direction_lambda: 1.0  # not in the paper: bone directions, which MRO keeps, weighted alike however short
  whole_skeleton: true   # not in the paper: every decoder joint sees all bone lengths (see SRVAEConfig)
  # Not in the paper either: L1 on the steps of feet the target plants. At 20 (session 4, whole model) it cost
  # R-precision; at 5, retraining the decoder alone, it lowered the decoded skating 0.38 → 0.25 with the same
  # action accuracy (train windows; MODEL_CARD.md).
  planted_foot_lambda: 5.0
train:
  batch_size: 32
  window: 64
  # The bundled SR-VAE's encoder and codebooks came from three runs, each warm-started (--init-from) from the
  # last: 3,200, 8,000 and 10,500 steps. The last ran this schedule: constant lr, ×0.1 for its final 1,500 steps
  # (on 2 CPU ranks, ~140 steps/min). Its decoder was then retrained twice with small_decoder.yaml.
  max_steps: 10500
  lr_milestones: [9000]
  lr_gamma: 0.1
  warmup_steps: 300
  lr: 2.0e-4
  log_every: 25
  val_every: 500
  val_batches: 4
  checkpoint_every: 250
  normalizer_windows: 2048
