# Continue the crop-trained small masked transformer (--init-from) for longer: its token accuracy was still
# rising and train ≈ validation accuracy (no overfitting at 3,000 steps). Everything else as small_crops.yaml.
base: small_crops.yaml
train:
  max_steps: 6000
  lr_milestones: [5000]
  lr: 1.0e-4
