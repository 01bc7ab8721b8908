# Fine-tune trained small token models (--init-from) with caption paraphrases (text_augmentation): half of the
# training captions are other wordings of the motion's label (model/dataset/captions.yaml `paraphrases`). The
# tokens, sizes and everything else as small.yaml.
base: small.yaml
text_augmentation:
  share: 0.5          # of training captions drawn from the label's paraphrases instead of its corpus captions
  per_label: 24       # paraphrases per (content, style) label
  seed: 11
train:
  max_steps: 3000
  lr_milestones: [2500]
  warmup_steps: 100
  lr: 1.0e-4
