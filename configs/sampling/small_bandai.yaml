# Default sampling options of the bundled model (models/default, `omniskel bundle build --sampling <this file>`).
# Fields not given keep the paper's / MoMask's settings (SamplingOptions in model/pipeline.py: 10 steps,
# temperature 1, top-k filter 0.9).
#
# Chosen on generations from `train` captions at their clips' lengths (runs/s7/diag_cfg_train*.py): without
# guidance (scale 1) the evaluator recognised the captioned action about 0.04 more often than at the paper's
# 4 / 5 (608 clips in four samples; guidance 4 turned walks into runs). Guidance 1 vs 5 on the residual
# transformer was a tie there, and scale 1 skips the unconditional passes: half the transformer work.
sampling:
  guidance_mask: 1.0
  guidance_res: 1.0
