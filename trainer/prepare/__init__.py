"""Dataset preparation (pdgs-prepare): video -> frames, tracking, face model, masks, features,
phonemes, split (docs/dataset-format.md)."""

from pdgs.trainer.prepare import quiet_imports

quiet_imports.install()  # before any stage imports mediapipe: no stray protobuf line on stderr
