"""Posture presets of the animator's panel as torque / pin sets (no bpy needed).

A preset is a set of direct torques (paper Eq. 15's input ``tau_hat``, stiffness x
degrees) plus the DOFs it releases: applying one zeroes every torque, unpins every
DOF that is not keyed and sets the preset's torques; the live solve (and its
natural-posture rules) fills in the rest. Values are hand_rig choices set by eye on
the default model; the tests check each preset's defining feature (e.g. ``point``:
index extended, the other fingers curled).
"""

from __future__ import annotations

from ..core.errors import HandRigError
from ..core.skeleton import DOF_NAMES

_FINGERS = ("index", "middle", "ring", "little")


def _curl(mcp, pip, dip, fingers=_FINGERS):
    out = {}
    for f in fingers:
        out[f"{f}.mcp.flex"] = mcp
        out[f"{f}.pip.flex"] = pip
        out[f"{f}.dip.flex"] = dip
    return out


#: name -> (description, {dof: torque}).
PRESETS = {
    "relaxed": ("No input: the model's natural resting posture", {}),
    "fist": ("Every finger curled, thumb across the fingers", {
        **_curl(220.0, 260.0, 160.0),
        "thumb.tm.flex": 90.0, "thumb.tm.abd": 90.0, "thumb.mcp.flex": 90.0,
        "thumb.ip.flex": 90.0}),
    "point": ("Index extended, the other fingers curled", {
        **_curl(220.0, 260.0, 160.0, ("middle", "ring", "little")),
        "index.mcp.flex": -120.0, "index.pip.flex": -40.0, "index.dip.flex": -20.0,
        "thumb.tm.flex": 40.0, "thumb.tm.abd": 60.0, "thumb.mcp.flex": 40.0,
        "thumb.ip.flex": 30.0}),
    "pinch": ("Thumb and index tips brought together", {
        "thumb.tm.flex": 60.0, "thumb.tm.abd": 150.0, "thumb.mcp.flex": 40.0,
        "thumb.ip.flex": 40.0, "index.mcp.flex": 90.0, "index.pip.flex": 90.0,
        "index.dip.flex": 40.0}),
    "spread": ("Fingers extended and abducted", {
        **_curl(-40.0, -15.0, -5.0),
        "thumb.tm.abd": 150.0, "thumb.tm.flex": -10.0, "index.mcp.abd": 60.0,
        "middle.mcp.abd": 0.0, "ring.mcp.abd": 60.0, "little.mcp.abd": 90.0}),
    "grasp": ("Power grasp around a cylinder", {
        **_curl(130.0, 120.0, 50.0),
        "thumb.tm.flex": 30.0, "thumb.tm.abd": 90.0, "thumb.mcp.flex": 20.0,
        "thumb.ip.flex": 20.0}),
}


def preset_torques(name):
    """The 25 direct torques of a preset.

    Parameters
    ----------
    name : str
        A key of :data:`PRESETS`.

    Returns
    -------
    dict
        Every DOF name -> torque (0 where the preset sets none).
    """
    if name not in PRESETS:
        raise HandRigError(f"unknown preset {name!r}; expected one of {', '.join(PRESETS)}",
                           where="preset")
    torques = dict.fromkeys(DOF_NAMES, 0.0)
    torques.update(PRESETS[name][1])
    return torques
