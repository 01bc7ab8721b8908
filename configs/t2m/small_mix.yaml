# Continue the bundled small token models (--init-from models/default, through configs/train/small_mix.yaml)
# on the tokens of the mix (configs/data/mix.yaml) made by the SR-VAE continued with configs/vae/small_mix.yaml.
# Crops and paraphrases as the bundled models were trained (small_crops.yaml); a fresh, short schedule.
base: small_crops.yaml
train:
  max_steps: 3000
  lr_milestones: [2500]
  warmup_steps: 100
  lr: 1.0e-4
length_train:
  max_steps: 2000
