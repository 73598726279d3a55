"""The torso of a frame, one definition for pdgs-eval's torso PSNR (pdgs.eval.metrics.regions) and
the trainer's torso refinement (trainer/torso.py): the person mask outside the face hull dilated
by FACE_DILATE x the frame size (the jaw line belongs to the face). Torch-free: uint8 masks."""

from __future__ import annotations

import cv2
import numpy as np

FACE_DILATE = 0.02  # of the frame size: the jaw line belongs to the face
THRESHOLD = 128  # a mask pixel is in when >= this (uint8 masks)


def torso_mask(person: np.ndarray, face: np.ndarray) -> np.ndarray:
    """[R, R] bool: person and not the (dilated) face, from uint8 masks [R, R]."""
    r = person.shape[0]
    k = max(1, int(round(FACE_DILATE * r))) * 2 + 1
    face = cv2.dilate((face >= THRESHOLD).astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    return (person >= THRESHOLD) & ~face
