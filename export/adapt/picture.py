"""``dmn-adapt --vis``: one picture of what adaptation did, a row per scored pair: the left image, the start's
disparity, the adapted model's, the teacher's (holes black) and the adapted model's confidence."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from dmn_runtime.io.formats import colorize
from dmn_runtime.io.images import write_image

from dmn_export.adapt.data import AdaptPair

COLUMNS = ("left", "start", "adapted", "teacher", "confidence")
LABEL_SCALE = 0.6


def _labelled(image: np.ndarray, text: str) -> np.ndarray:
    """uint8 H x W x 3 RGB -> a copy with ``text`` in its top-left corner (white on a dark band)."""
    image = np.ascontiguousarray(image).copy()
    (width, height), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, LABEL_SCALE, 1)
    image[:height + 10, :width + 10] //= 3
    cv2.putText(image, text, (5, height + 4), cv2.FONT_HERSHEY_SIMPLEX, LABEL_SCALE, (255, 255, 255), 1, cv2.LINE_AA)
    return image


def report_row(left: np.ndarray, start: np.ndarray, adapted: np.ndarray, teacher: np.ndarray,
               confidence: np.ndarray) -> np.ndarray:
    """uint8/uint16 H x W[, C] left image; float32 H x W disparities px (teacher NaN = none), confidence in [0, 1]
    -> uint8 H x 5W x 3 RGB, the disparities on one colour range (the adapted map's 99th percentile, x1.1)."""
    top = max(float(np.percentile(adapted, 99)) * 1.1, 1.0)
    view = left if left.dtype == np.uint8 else (left >> 8).astype(np.uint8)
    view = np.repeat(view[..., None], 3, 2) if view.ndim == 2 else (np.repeat(view, 3, 2) if view.shape[2] == 1
                                                                      else view[..., :3])
    gray = np.repeat((np.clip(confidence, 0, 1) * 255).astype(np.uint8)[..., None], 3, 2)
    teacher_colours = colorize(np.nan_to_num(teacher, nan=0.0), top)
    teacher_colours[~np.isfinite(teacher)] = 0
    panels = (view, colorize(start, top), colorize(adapted, top), teacher_colours, gray)
    return np.concatenate([_labelled(panel, name) for panel, name in zip(panels, COLUMNS)], axis=1)


def write_report(path: Path, head, pairs: list[AdaptPair], images: list, indices: list[int],
                 teachers: list[np.ndarray]) -> None:
    """The --vis picture of the pairs ``indices`` (their ``images`` as read), rows of one width, to ``path``."""
    rows = []
    head.eval()
    with torch.no_grad():
        for index, image in zip(indices, images):
            pair = pairs[index]
            disparity, _, logit = head(pair.left, pair.right, pair.base)
            rows.append(report_row(image.left, pair.base[0, 0].numpy(), disparity[0, 0].numpy(), teachers[index],
                                   torch.sigmoid(logit)[0, 0].numpy()))
    width = max(row.shape[1] for row in rows)
    rows = [cv2.resize(row, (width, round(row.shape[0] * width / row.shape[1]))) if row.shape[1] != width else row
            for row in rows]
    write_image(path, np.concatenate(rows, axis=0))
