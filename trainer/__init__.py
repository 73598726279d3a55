"""The offline trainer (PyTorch): prepare a dataset from a video, train, export.

Importing it before torch turns on MKL's conditional numerical reproducibility (MKL_CBWR=AUTO,
unless the environment sets it): without it MKL's CPU kernels may round differently with the
memory alignment of their inputs, so that two processes running the same steps can differ in
the last bit, and a run killed and resumed would not end with the uninterrupted run's checkpoint.
"""

import os

os.environ.setdefault("MKL_CBWR", "AUTO")
