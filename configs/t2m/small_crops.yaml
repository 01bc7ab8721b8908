# Fine-tune the paraphrase-trained small token models (--init-from) with crops of the token sequences
# (token_crop, train/t2m.py TokenCrop): half the training sequences are cut to a random window of at least half
# their tokens, so that a short clip is not taken for a run. Captions and paraphrases as small_paraphrases.yaml.
base: small_paraphrases.yaml
token_crop:
  share: 0.5
  min_share: 0.5
