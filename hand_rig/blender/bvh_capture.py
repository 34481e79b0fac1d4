"""BVH captures read with Blender's bundled BVH importer (``io_anim_bvh``).

The importer builds an armature with an action; the bones' heads and tails are
sampled at every frame of the action and become joint-centre markers (name map:
:mod:`hand_rig.core.bvh`), from which the joint angles are measured like 3-D
markers (:func:`hand_rig.core.capture.angles_from_markers`). That makes the result
independent of the file's axis conventions and rest orientations. The imported
objects, armature data and action are removed again, also on error, so the scene is
left as it was.

Works headless and from the UI; ``read_bvh`` is a plain function (the CLI ``fit``
and ``evaluate`` commands call it for ``.bvh`` files when run with Blender's Python).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..core.bvh import points_from_bones, read_bvh_map, resolve_map
from ..core.capture import Capture, angles_from_markers
from ..core.errors import HandRigError
from ..core.skeleton import Skeleton

log = logging.getLogger(__name__)


def _importer():
    import bpy

    if not hasattr(bpy.ops.import_anim, "bvh"):
        import addon_utils

        addon_utils.enable("io_anim_bvh", default_set=False)
    if not hasattr(bpy.ops.import_anim, "bvh"):
        raise HandRigError("Blender's BVH importer (io_anim_bvh) is not available")
    return bpy.ops.import_anim.bvh


def _sample(obj, scene, frames):
    """Armature-space heads and tails of every bone at each frame."""
    names = [b.name for b in obj.data.bones]
    heads = {n: np.empty((len(frames), 3)) for n in names}
    tails = {n: np.empty((len(frames), 3)) for n in names}
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        for pb in obj.pose.bones:
            heads[pb.name][i] = pb.head
            tails[pb.name][i] = pb.tail
    return heads, tails


def read_bvh(path, side=None, map_path=None, skeleton=None, report=None):
    """Read a BVH file with finger channels into a capture.

    Parameters
    ----------
    path : str or os.PathLike
        The BVH file.
    side : {"R", "L"}, optional
        Hand side; default: from the map file, else detected from the joint names.
    map_path : str or os.PathLike, optional
        Name-map file (:func:`hand_rig.core.bvh.read_bvh_map`).
    skeleton : Skeleton, optional
        Rest geometry to measure against; default ``Skeleton.default(side)``.
    report : callable, optional
        ``report(message)`` progress.

    Returns
    -------
    Capture

    Raises
    ------
    HandRigError
        Missing or unreadable file, no hand joints, a mapped joint missing.
    """
    import bpy

    path = Path(path)
    if not path.is_file():
        raise HandRigError("no such file", where=str(path))
    bones = None
    if map_path:
        map_side, bones = read_bvh_map(map_path)
        side = side or map_side
    op = _importer()
    before_obj = set(bpy.data.objects)
    before_arm = set(bpy.data.armatures)
    before_act = set(bpy.data.actions)
    scene = bpy.context.scene
    frame0 = scene.frame_current
    try:
        try:
            op(filepath=str(path), update_scene_fps=False, update_scene_duration=False,
               use_fps_scale=False)
        except (RuntimeError, ValueError, IndexError) as exc:
            msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            raise HandRigError(f"not a readable BVH file ({msg})", where=str(path)) from None
        new = [o for o in bpy.data.objects if o not in before_obj and o.type == "ARMATURE"]
        if not new:
            raise HandRigError("the BVH importer made no armature", where=str(path))
        obj = new[0]
        try:
            side, found = resolve_map([b.name for b in obj.data.bones], side, bones)
        except HandRigError as exc:
            raise HandRigError(exc.detail, where=f"{path}: {exc.where}") from None
        ad = obj.animation_data
        action = ad.action if ad else None
        if action is None:
            raise HandRigError("the BVH file has no motion", where=str(path))
        start, end = (int(round(v)) for v in action.frame_range)
        frames = np.arange(start, end + 1)
        if report:
            report(f"{path.name}: {len(found)} hand bones mapped, {len(frames)} frames")
        heads, tails = _sample(obj, scene, frames)
        pts = points_from_bones(heads, tails, found)
        skel = skeleton or Skeleton.default(side)
        angles = angles_from_markers(pts, skel, where=str(path))
    finally:
        for o in [o for o in bpy.data.objects if o not in before_obj]:
            bpy.data.objects.remove(o, do_unlink=True)
        for a in [a for a in bpy.data.armatures if a not in before_arm]:
            bpy.data.armatures.remove(a)
        for a in [a for a in bpy.data.actions if a not in before_act]:
            bpy.data.actions.remove(a)
        scene.frame_set(frame0)
    missing = [n for n in ("index.proximal", "middle.proximal") if n not in found]
    warnings = [f"{path}: no BVH joint for {m}" for m in missing]
    for w in warnings:
        log.warning(w)
    return Capture(str(path), angles, frames, None, None, warnings)
