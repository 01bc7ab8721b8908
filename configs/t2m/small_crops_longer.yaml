# A further continuation (--init-from) of the masked transformer trained with small_crops_more.yaml: after its
# 6,000 steps the validation loss was still falling by ~0.01 per 1,000 steps. 9,000 steps, the rate drop later.
base: small_crops_more.yaml
train:
  max_steps: 9000
  lr_milestones: [7000]
