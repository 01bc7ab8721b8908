# Default sampling options of the bundled model (models/default, `omniskel bundle build --sampling <this file>`).
# Fields not given keep the paper's / MoMask's settings (SamplingOptions in model/pipeline.py: 10 steps,
# temperature 1, top-k filter 0.9).
#
# Chosen on generations from `train` captions (never `test`), canonical skeleton, 10 clips per action, scored by
# the project evaluator's action accuracy (runs of 2026-12-17, session 7's bundle):
#
#   guidance masked / residual   at each clip's own length   all at 3 s   mean
#   1 / 1                        0.86                        0.68         0.77
#   2 / 1 (these)                0.83                        0.77         0.80
#   2 / 5                        0.84                        0.77         0.805
#   4 / 5 (the paper's)          0.82                        0.77         0.795
#
# The differences are within the noise of 100 clips, apart from guidance 1 at 3 s. 2 / 1 is as good as the
# best, and a residual scale of 1 skips that transformer's unconditional passes (half its work).
sampling:
  guidance_mask: 2.0
  guidance_res: 1.0
