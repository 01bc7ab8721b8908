# Default sampling options of the bundled model (models/default, `omniskel bundle build --sampling <this file>`).
# Fields not given keep the paper's / MoMask's settings (SamplingOptions in model/request.py: 10 steps,
# temperature 1, filtered_out_fraction 0.9, MoMask's top-k filter).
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
#
# Re-checked in session 8 on the same bundle (`train` captions at each clip's length, 320 clips per skeleton set,
# project evaluator; runs/s8/choose_sampling.py): no other knob moved R-precision or FID beyond the noise of
# about ±0.015, so the rest stays at the paper's settings.
#
#   steps, guidance m / r, temperature, filtered out   R-precision top-3 canonical / random   FID canonical / random
#   10, 2 / 1, 1.0, 0.9 (these)                         0.841 / 0.825                          0.278 / 0.231
#   10, 2 / 1, 0.8, 0.9                                 0.838 / 0.828                          0.280 / 0.226
#   10, 2 / 1, 0.6, 0.9                                 0.816 / 0.825                          0.277 / 0.227
#   10, 2 / 1, 1.0, 0.95                                0.825 / 0.803                          0.276 / 0.237
#   15, 2 / 1, 1.0, 0.9                                 0.831 / 0.841                          0.278 / 0.225
#   10, 3 / 1, 1.0, 0.9                                 0.831 / 0.831                          0.283 / 0.240
sampling:
  guidance_mask: 2.0
  guidance_res: 1.0
