# The small masked transformer with gated cross-attention to the caption's word pieces (`word_attention`,
# model/token_transformer.py), fine-tuned from the pooled-only model (--init-from: the new parts start at a gate
# of 0, i.e. as the old model). Why: one pooled MiniLM vector blurs "left" / "right" and "wave" / "raise", and
# half the text-control misses of session 9 came from prompts the pooled vector already put near the wrong
# captions. Everything else as small_crops_more.yaml (paraphrases, token crops).
base: small_crops_more.yaml
mask:
  word_attention: true
train:
  max_steps: 3000
  lr_milestones: [2500]
  lr: 2.0e-4
  warmup_steps: 200
