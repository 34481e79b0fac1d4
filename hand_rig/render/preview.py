"""A contact sheet of finished dataset samples with their annotations drawn on them.

``python -m hand_rig dataset --out DIR --export preview --export-to sheet.png``: for the
first ``count`` finished samples (by index), the rendered image with the 21 keypoints
(green visible, red occluded) and the bones between them, beside the link mask in colour
when the dataset has one. For checking a dataset by eye; the pixels come from Blender's
image reader, the drawing from :mod:`hand_rig.core.dataset.overlay`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.dataset import overlay
from ..core.dataset.export import iter_annotations
from ..core.errors import HandRigError
from .png import read_png, write_png


def dataset_preview(dataset_dir, path, count=8, columns=4, tile=192):
    """Write a preview sheet of a dataset's first finished samples.

    Parameters
    ----------
    dataset_dir : str or os.PathLike
        A dataset directory (``python -m hand_rig dataset --out``).
    path : str or os.PathLike
        Output ``.png``.
    count : int
        Samples shown (at most).
    columns : int
        Tiles per row (a sample with a mask takes two).
    tile : int
        Tile size, pixels.

    Returns
    -------
    int
        Samples shown.

    Raises
    ------
    HandRigError
        Not a dataset, no finished sample, no rendered images, a bad destination or size.
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise HandRigError("expected a .png file", where=str(path))
    if not path.parent.is_dir():
        raise HandRigError("folder does not exist", where=str(path.parent))
    for name, v, lo, hi in (("count", count, 1, 1000), ("columns", columns, 1, 64),
                            ("tile", tile, 16, 2048)):
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise HandRigError(f"expected an integer between {lo} and {hi}; got {v!r}",
                               where=name)
    root = Path(dataset_dir)
    anns = iter_annotations(root, limit=count)  # only the annotations shown are read
    if not anns:
        raise HandRigError("the dataset has no finished sample yet", where=str(root))
    tiles = []
    for index, ann in anns:
        files = ann.get("files", {})
        if "image" not in files:
            raise HandRigError("no rendered image (generated with --annotations-only?)",
                               where=f"sample {index}")
        image = read_png(root / files["image"])[..., :3]
        mask = None
        if "mask" in files:
            mask = np.round(read_png(root / files["mask"])[..., 0] * 255).astype(np.int64)
        tiles += overlay.sample_tiles(image, ann, tile, mask)
    write_png(overlay.contact_sheet(tiles, columns), path)
    return len(anns)
