"""The paper's experiment rendered headless: frames, a contact sheet and a short video.

Only the thumb and the middle finger are keyed (Fig. 16); the equilibrium moves every
other finger. :func:`run_demo` solves and renders the sequence to ``out_dir``::

    out/frames/frame_0001.png … (+ one annotation JSON per frame, masks)
    out/contact_sheet.png
    out/demo.mp4                 (Blender's FFmpeg output, H.264)
"""

from __future__ import annotations

import copy
import logging
import os
import time
from pathlib import Path

from ..core.dataset.sequence import parse_sequence
from ..core.errors import HandRigError
from ..core.jsonio import replacing, temp_name

log = logging.getLogger(__name__)

_THUMB = ("thumb.tm.flex", "thumb.tm.abd", "thumb.mcp.flex", "thumb.ip.flex")
_MIDDLE = ("middle.mcp.flex", "middle.pip.flex", "middle.dip.flex")
_CLOSED = dict(zip(_THUMB + _MIDDLE, (35.0, 45.0, 30.0, 40.0, 80.0, 95.0, 60.0)))

#: The demo sequence (also ``samples/sequences/fig16_thumb_middle.json``).
FIG16 = {
    "format": "hand_rig.sequence", "version": 1,
    "description": "Paper Fig. 16: only the thumb and the middle finger are keyed; the "
                   "equilibrium moves every other finger.",
    "hand": {"side": "R"}, "fps": 12, "interpolation": "smooth",
    "keys": [{"frame": 1, "angles_deg": {k: 0.0 for k in _CLOSED}},
             {"frame": 12, "angles_deg": dict(_CLOSED)},
             {"frame": 24, "angles_deg": {k: 0.0 for k in _CLOSED}}],
    "cameras": [{"name": "palmar", "azimuth_deg": 25.0, "elevation_deg": 15.0}],
    "render": {"resolution": [320, 320], "engine": "WORKBENCH", "passes": ["image", "mask"]},
}


def contact_sheet(frames, path, columns=6, tile=160):
    """Tile PNG frames into one PNG (read and written by Blender).

    Parameters
    ----------
    frames : list of pathlib.Path
    path : pathlib.Path
        Output PNG.
    columns : int
    tile : int
        Tile size in pixels (frames are resampled to it, nearest neighbour).
    """
    from ..core.dataset import overlay
    from .png import read_png, write_png

    tiles = [overlay.resize_nearest(read_png(f)[..., :3], (tile, tile)) for f in frames]
    write_png(overlay.contact_sheet(tiles, columns, gap=0), path)


def make_video(frames, path, fps=12):
    """Encode PNG frames to an H.264 MP4 with Blender's FFmpeg (sequencer).

    Parameters
    ----------
    frames : list of pathlib.Path
        Same folder, in order.
    path : pathlib.Path
    fps : int

    Returns
    -------
    bool
        False when this Blender has no FFmpeg (the video is skipped with a warning).
    """
    import bpy

    if not getattr(bpy.app.build_options, "codec_ffmpeg", False):
        log.warning("this Blender was built without FFmpeg: no video")
        return False
    vs = bpy.data.scenes.new("hand_rig_video")
    try:
        ed = vs.sequence_editor_create()
        strips = ed.strips if hasattr(ed, "strips") else ed.sequences
        s = strips.new_image(name="frames", filepath=str(frames[0]), channel=1, frame_start=1)
        for f in frames[1:]:
            s.elements.append(f.name)
        img = bpy.data.images.load(str(frames[0]), check_existing=False)
        w, h = img.size
        bpy.data.images.remove(img)
        r = vs.render
        r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
        r.fps = int(fps)
        vs.frame_start, vs.frame_end = 1, len(frames)
        ims = r.image_settings
        if hasattr(ims, "media_type"):
            ims.media_type = "VIDEO"
        ims.file_format = "FFMPEG"
        r.ffmpeg.format = "MPEG4"
        r.ffmpeg.codec = "H264"
        r.ffmpeg.constant_rate_factor = "MEDIUM"
        r.use_file_extension = False
        with replacing(path, temp_name(path)) as tmp:
            r.filepath = tmp
            with bpy.context.temp_override(scene=vs):
                bpy.ops.render.render(animation=True, scene=vs.name)
            if not os.path.isfile(tmp) or not os.path.getsize(tmp):
                raise HandRigError("Blender wrote no video", where=str(path))
    finally:
        bpy.data.scenes.remove(vs)
    return True


def fig16_document(frames=24, resolution=320, engine="WORKBENCH"):
    """The demo's sequence document for a number of frames (no Blender needed).

    Parameters
    ----------
    frames : int
        Frames in the sequence (>= 3; the hand closes by the middle frame and opens again).
    resolution : int
        Square image size in pixels.
    engine : str
        Render engine.

    Returns
    -------
    dict
        A ``hand_rig.sequence`` document.
    """
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 3:
        raise HandRigError(f"must be an integer >= 3; got {frames!r}", where="frames")
    doc = copy.deepcopy(FIG16)
    mid = (frames + 1) // 2
    doc["keys"][1]["frame"], doc["keys"][2]["frame"] = mid, frames
    doc["render"]["resolution"] = [int(resolution), int(resolution)]
    doc["render"]["engine"] = engine
    return doc


def run_demo(out_dir, *, frames=24, resolution=320, engine="WORKBENCH", video=True,
             progress_stream=None):
    """Solve and render the paper's Fig. 16 experiment headless.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Output directory (``frames/``, ``contact_sheet.png``, ``demo.mp4``).
    frames : int
        Frames in the sequence (>= 3; the hand closes and opens again).
    resolution : int
        Square image size in pixels.
    engine : {"WORKBENCH", "CYCLES", "EEVEE"}
    video : bool
        Also encode ``demo.mp4``.
    progress_stream : file-like, optional
        Progress bar destination.

    Returns
    -------
    dict
        ``frames`` (paths), ``contact_sheet``, ``video`` (path or None), ``seconds``,
        ``pinned`` (the keyed DOFs).
    """
    from .sequence import render_sequence

    t0 = time.perf_counter()
    doc = fig16_document(frames, resolution, engine)
    seq = parse_sequence(doc)
    out = Path(out_dir)
    res = render_sequence(seq, out / "frames", progress_stream=progress_stream)
    pngs = [out / "frames" / f"{s}.png" for s in res["stems"]]
    sheet = out / "contact_sheet.png"
    contact_sheet(pngs, sheet)
    mp4 = out / "demo.mp4"
    made = make_video(pngs, mp4, fps=seq.fps) if video else False
    secs = time.perf_counter() - t0
    log.info("demo: %d frames, contact sheet and %s in %.1f s", len(pngs),
             "video" if made else "no video", secs)
    return {"frames": [str(p) for p in pngs], "contact_sheet": str(sheet),
            "video": str(mp4) if made else None, "seconds": secs,
            "pinned": sorted(seq.pins)}
