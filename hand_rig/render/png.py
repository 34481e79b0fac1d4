"""PNG pictures in and out of numpy through Blender's image API (no other image library)."""

from __future__ import annotations

import numpy as np


def read_png(path):
    """Pixels of an image file as ``(H, W, C)`` float in 0..1, row 0 at the top.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    numpy.ndarray
        ``C`` is the file's channel count as Blender loads it (3 or 4; 4 for grey PNGs
        too, with equal RGB).
    """
    import bpy

    img = bpy.data.images.load(str(path), check_existing=False)
    try:
        w, h = img.size
        px = np.empty(w * h * img.channels, dtype=np.float32)
        img.pixels.foreach_get(px)
        return px.reshape(h, w, img.channels)[::-1]
    finally:
        bpy.data.images.remove(img)


def write_png(pixels, path):
    """Write ``(H, W, 3)`` float RGB (row 0 at the top) to ``path`` atomically.

    Parameters
    ----------
    pixels : numpy.ndarray
    path : str or os.PathLike
    """
    import bpy

    from ..core.jsonio import replacing, temp_name

    px = np.asarray(pixels, dtype=np.float32)
    h, w = px.shape[:2]
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[..., :3] = px[..., :3]
    img = bpy.data.images.new("hand_rig_png", w, h, alpha=False)
    try:
        with replacing(path, temp_name(path)) as tmp:
            img.pixels.foreach_set(rgba[::-1].ravel())  # Blender stores rows bottom-up
            img.filepath_raw = tmp
            img.file_format = "PNG"
            img.save()
    finally:
        bpy.data.images.remove(img)
