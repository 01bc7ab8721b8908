# The bundled default model's run on the five-corpus mix (issue 23):
#   omniskel train all --config configs/train/small_mix.yaml --corpus configs/data/mix.yaml --data . --out runs/mix
# Every training stage continues the previous default bundle's weights (init_from) on the mix; the project
# evaluator is trained afresh (it classifies the mix's actions).
vae: ../vae/small_mix.yaml
t2m: ../t2m/small_mix.yaml
evaluator: ../evaluator/small.yaml
init_from: ../../models/default
text_encoder: null
sampling: ../sampling/small_bandai.yaml
max_steps: {}
bundle_name: omniskel-small-mix
