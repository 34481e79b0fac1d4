"""Portable F-curve access for Blender 4.2, 4.4+ (slotted actions) and 5.0+.

4.2 has ``Action.fcurves``; 4.4 added slots with one channelbag of F-curves each
(``bpy_extras.anim_utils``); 5.0 removed ``Action.fcurves``.

Nothing here keeps F-curve or action references across calls: they dangle after
undo and file reload. Functions take the animated ID and look the curves up.
"""

from __future__ import annotations

import bpy

CLASSES = ()


def fcurves_of(id_data):
    """The F-curves animating ``id_data`` through its active action, or ``None``.

    Parameters
    ----------
    id_data : bpy.types.ID
        An animated ID (object, armature data...).

    Returns
    -------
    bpy_prop_collection or None
        The F-curve collection (4.2: ``action.fcurves``; 4.4+: the assigned slot's
        channelbag), ``None`` when the ID has no action or no curves for its slot.
    """
    ad = id_data.animation_data
    if ad is None:
        return None
    action = ad.action
    if action is None:
        return None
    if _slotted():
        slot = ad.action_slot
        if slot is None:
            return None
        # As bpy_extras.anim_utils.action_get_channelbag_for_slot (the first
        # channelbag of the slot over layers and strips), inlined: this runs every frame.
        for layer in action.layers:
            for strip in layer.strips:
                bag = strip.channelbag(slot)
                if bag is not None:
                    return bag.fcurves
        return None
    return action.fcurves


_SLOTTED = []


def _slotted():
    """Whether this Blender has slotted actions (4.4+), looked up once."""
    if not _SLOTTED:
        _SLOTTED.append("action_slot" in bpy.types.AnimData.bl_rna.properties)
    return _SLOTTED[0]


def ensure_fcurves(id_data, action_name):
    """F-curve collection of ``id_data``'s action, creating action and slot if needed.

    Parameters
    ----------
    id_data : bpy.types.ID
        The ID to animate.
    action_name : str
        Name of the action created when the ID has none.

    Returns
    -------
    bpy_prop_collection
        Supports ``new(data_path, index=..., action_group=...)``, ``find`` and
        ``remove``.
    """
    ad = id_data.animation_data or id_data.animation_data_create()
    if ad.action is None:
        ad.action = bpy.data.actions.new(action_name)
    action = ad.action
    if "action_slot" in ad.bl_rna.properties:
        from bpy_extras import anim_utils

        if ad.action_slot is None:
            slot = None
            suitable = getattr(anim_utils, "action_get_first_suitable_slot", None)
            if suitable is not None:
                slot = suitable(action, id_data.id_type)
            if slot is None:
                slot = action.slots.new(id_data.id_type, id_data.name)
            ad.action_slot = slot
        return anim_utils.action_ensure_channelbag_for_slot(action, ad.action_slot).fcurves
    return action.fcurves


def _new_params(fcurves):
    return {p.identifier for p in fcurves.bl_rna.functions["new"].parameters}


def set_keys(fcurves, data_path, index, frames, values, group=None, interpolation="LINEAR"):
    """Replace the F-curve ``(data_path, index)`` by one with the given keys.

    Parameters
    ----------
    fcurves : bpy_prop_collection
        From :func:`ensure_fcurves`.
    data_path : str
        RNA path, e.g. ``'pose.bones["index.proximal.R"].rotation_euler'``.
    index : int
        Array index.
    frames, values : numpy.ndarray
        Shape ``(N,)`` each: key frames and values (radians for rotations).
    group : str, optional
        Action group (e.g. the bone name) for new curves.
    interpolation : str
        Interpolation of every key.
    """
    import numpy as np

    fc = fcurves.find(data_path, index=index)
    if fc is not None:
        fcurves.remove(fc)
    if "group_name" in _new_params(fcurves):  # 4.4+ channelbag
        fc = fcurves.new(data_path, index=index, group_name=group or "")
    else:
        fc = fcurves.new(data_path, index=index, action_group=group or "")
    n = len(frames)
    fc.keyframe_points.add(n)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    fc.keyframe_points.foreach_set("co", co)
    fc.keyframe_points.foreach_set("handle_left", co)
    fc.keyframe_points.foreach_set("handle_right", co)
    interp = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[interpolation].value
    fc.keyframe_points.foreach_set("interpolation", np.full(n, interp, dtype=np.int32))
    fc.update()
    return fc
