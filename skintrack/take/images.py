"""Image sequences (``images/<cam>/<frame>.jpg|png``) and mask sequences (``mask/<cam>/<frame>.png``).

Frames are the folder's image files in sorted name order (EasyMocap names them 000000.jpg, ...); frame
index i is the i-th file. Reading is one image at a time; an unreadable image is reported with its index
and replaced by the previous good frame (the next good one at the start of a range).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np

from skintrack.errors import InputError

log = logging.getLogger(__name__)

#: Image file extensions recognised in image and mask folders.
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")

Problem = Callable[[str], None]


def list_images(folder: str | Path) -> tuple[Path, ...]:
    """The image files of `folder` in sorted name order; InputError if it is missing or has none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("image folder does not exist", folder)
    files = tuple(sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file()))
    if not files:
        raise InputError(f"no images ({', '.join(IMAGE_EXTENSIONS)})", folder)
    return files


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image file; InputError if unreadable."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError("unreadable image", path)
    return int(image.shape[1]), int(image.shape[0])


def _read_sequence(
    files: tuple[Path, ...], start: int, stop: int, flags: int, what: str, on_problem: Problem
) -> Iterator[tuple[int, np.ndarray]]:
    last = None
    pending: list[int] = []  # indices before the first good image
    for index in range(start, stop):
        image = cv2.imread(str(files[index]), flags)
        if image is None:
            on_problem(
                f"{files[index]}: unreadable {what} (frame {index}); repeating the "
                f"{'previous' if last is not None else 'next'} good one"
            )
            if last is None:
                pending.append(index)
                continue
            image = last
        else:
            for missing in pending:
                yield missing, image
            pending = []
        yield index, image
        last = image
    if pending:
        raise InputError(f"no readable {what} in frames {start}-{stop - 1}", files[start].parent)


def read_images(
    files: tuple[Path, ...], start: int, stop: int, on_problem: Problem = log.warning
) -> Iterator[tuple[int, np.ndarray]]:
    """(index, (H, W, 3) uint8 BGR) for files[start:stop], one image at a time."""
    return _read_sequence(files, start, stop, cv2.IMREAD_COLOR, "image", on_problem)


def read_masks(
    files: tuple[Path, ...], start: int, stop: int, on_problem: Problem = log.warning
) -> Iterator[tuple[int, np.ndarray]]:
    """(index, (H, W) bool mask, True where the subject is: grey value > 127) for files[start:stop]."""
    for index, image in _read_sequence(files, start, stop, cv2.IMREAD_GRAYSCALE, "mask", on_problem):
        yield index, image > 127
