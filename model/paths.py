"""Where the package finds its files, the same way in a checkout and in an installed wheel.

pyproject.toml's package-dir gives the wheel the checkout's layout under omniskel/ (model/, service/, configs/,
proto/), so one root serves both. The model weights are the exception: models/default and models/evaluator are
trained on the Bandai Namco corpus and inherit its CC BY-NC 4.0 licence, while the code is Apache-2.0, so they
stay out of the wheel. A checkout (or editable install) finds them in models/; anything else names them with
OMNISKEL_BUNDLE and OMNISKEL_EVALUATOR (the serving and training images do).
"""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # the checkout, or site-packages/omniskel in an installed wheel
CONFIG_DIR = ROOT / "configs"  # every config file; packaged as omniskel/configs
PROTO_DIR = ROOT / "proto"  # the gRPC contract (omniskel/v1/motion.proto); packaged as omniskel/proto
MODELS_DIR = ROOT / "models"  # the committed weights: in a checkout only

BUNDLE_ENV = "OMNISKEL_BUNDLE"  # also the service setting `bundle` (service/settings.py)
EVALUATOR_ENV = "OMNISKEL_EVALUATOR"

# The bundled default model and the project evaluator (every table is measured with it): the env var, else models/.
DEFAULT_BUNDLE = Path(os.environ.get(BUNDLE_ENV) or MODELS_DIR / "default")
DEFAULT_EVALUATOR = Path(os.environ.get(EVALUATOR_ENV) or MODELS_DIR / "evaluator")

NO_BUNDLE_HINT = (
    f"set {BUNDLE_ENV}=/path/to/bundle or pass --bundle PATH; an installed package carries no weights (the default "
    "model is CC BY-NC 4.0: a checkout's models/default), and `omniskel bundle random --out DIR` writes an "
    "untrained one for trying things out"
)
