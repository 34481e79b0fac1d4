"""BVH bone names -> hand_rig links, and a BVH writer for test and sample data.

BVH files are *read* with Blender's bundled BVH importer (the Blender layer,
``hand_rig.blender.bvh_capture``); what is format knowledge without Blender lives
here: the name map, and a small writer used to make the samples.

**Name map.** A BVH joint is a bone; its head is a joint centre. The map names,
for each hand_rig link (``LINK_NAMES``, e.g. ``index.proximal``), the BVH joint that
is that link; the link's head marker is the joint's head, and a distal link's tail
(the End Site) is the fingertip. The DOFs a link carries are those of SPEC §1
(e.g. ``index.proximal`` carries ``index.mcp.flex`` and ``index.mcp.abd``). The
angles are then measured from the joint positions exactly as from markers
(:func:`hand_rig.core.capture.angles_from_markers`), so a BVH's own axis
conventions and rest orientations do not matter.

The default map (:func:`default_bvh_map`) knows two namings, tried in order:

* hand_rig's bone names, ``<link>.<R|L>`` (``index.proximal.R``);
* Mixamo-style names (any ``prefix:`` such as ``mixamorig:`` is ignored):
  ``RightHand`` (carpus), ``RightHandThumb1/2/3`` (thumb metacarpal, proximal,
  distal), ``RightHand<Finger>1/2/3`` (proximal, middle, distal) with fingers
  ``Index``, ``Middle``, ``Ring``, ``Pinky``, and, where a rig has metacarpal
  bones, ``RightHand<Finger>0``. ``Left...`` for a left hand.

Links the file does not have are skipped: a missing metacarpal head (index/middle
CMC, ring/little hm) is taken from the rest skeleton (it is rigid on the palm), so
a Mixamo hand without metacarpal bones still gives every MCP, PIP and DIP angle.

A map file is JSON ``{"format": "hand_rig.bvh_map", "side": "R",
"bones": {"index.proximal": "MyIndexA", ...}}``; its entries replace the defaults.
"""

from __future__ import annotations

import numpy as np

from .errors import HandRigError
from .jsonio import read_json
from .skeleton import LINK_NAMES, LINKS, Skeleton

BVH_MAP_FORMAT = "hand_rig.bvh_map"
_MIXAMO_FINGER = {"thumb": "Thumb", "index": "Index", "middle": "Middle", "ring": "Ring",
                  "little": "Pinky"}
_MIXAMO_SEG = {"metacarpal": 0, "proximal": 1, "middle": 2, "distal": 3}
_MIXAMO_THUMB = {"metacarpal": 1, "proximal": 2, "distal": 3}


def mixamo_name(link, side):
    """Mixamo-style BVH joint name of a link.

    Parameters
    ----------
    link : str
        A ``LINK_NAMES`` entry.
    side : {"R", "L"}
        Hand side.

    Returns
    -------
    str
        E.g. ``"RightHandIndex1"`` for ``index.proximal``.
    """
    lr = "Right" if side == "R" else "Left"
    if link == "carpus":
        return f"{lr}Hand"
    digit, seg = link.split(".")
    num = _MIXAMO_THUMB[seg] if digit == "thumb" else _MIXAMO_SEG[seg]
    return f"{lr}Hand{_MIXAMO_FINGER[digit]}{num}"


def default_bvh_map(side="R"):
    """The default map: link -> candidate BVH joint names, first found wins.

    Parameters
    ----------
    side : {"R", "L"}
        Hand side.

    Returns
    -------
    dict
        ``{link: [name, ...]}``.
    """
    return {link: [f"{link}.{side}", mixamo_name(link, side)] for link in LINK_NAMES}


def read_bvh_map(path):
    """Read a BVH name-map file.

    Parameters
    ----------
    path : str or os.PathLike
        JSON ``{"format": "hand_rig.bvh_map", "side": "R"|"L", "bones": {link: name}}``.

    Returns
    -------
    side : str or None
    bones : dict
        ``{link: name}``.
    """
    data = read_json(path)
    where = str(path)
    if not isinstance(data, dict) or data.get("format") != BVH_MAP_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise HandRigError(f"must be {BVH_MAP_FORMAT!r}; got {got!r}", where=f"{where}: format")
    side = data.get("side")
    if side not in (None, "R", "L"):
        raise HandRigError(f"side must be 'R' or 'L'; got {side!r}", where=f"{where}: side")
    bones = data.get("bones")
    if not isinstance(bones, dict) or not bones:
        raise HandRigError("expected an object {link: BVH joint name}", where=f"{where}: bones")
    for link, name in bones.items():
        if link not in LINK_NAMES:
            raise HandRigError(f"unknown link {link!r}; expected one of {', '.join(LINK_NAMES)}",
                               where=f"{where}: bones")
        if not isinstance(name, str) or not name:
            raise HandRigError(f"expected a BVH joint name; got {name!r}",
                               where=f"{where}: bones.{link}")
    return side, dict(bones)


def strip_namespace(name):
    """``"mixamorig:RightHand"`` -> ``"RightHand"``.

    Parameters
    ----------
    name : str
        A BVH joint name.

    Returns
    -------
    str
    """
    return name.rsplit(":", 1)[-1]


def resolve_map(names, side=None, bones=None):
    """Match the joints of a BVH file to links.

    Parameters
    ----------
    names : iterable of str
        The file's joint (bone) names.
    side : {"R", "L"}, optional
        Hand side; default: the side whose default names match more joints.
    bones : dict, optional
        User map ``{link: name}`` (from :func:`read_bvh_map`), overriding the default.

    Returns
    -------
    side : str
    found : dict
        ``{link: joint name as in the file}``.

    Raises
    ------
    HandRigError
        No hand joint recognised, or a user-mapped joint missing.
    """
    names = list(names)
    plain = {strip_namespace(n): n for n in names}
    sides = [side] if side else ["R", "L"]
    best = None
    for s in sides:
        found = {}
        for link, cands in default_bvh_map(s).items():
            for c in cands:
                if c in plain:
                    found[link] = plain[c]
                    break
        if best is None or len(found) > len(best[1]):
            best = (s, found)
    side, found = best
    for link, name in (bones or {}).items():
        if name in names:
            found[link] = name
        elif name in plain:
            found[link] = plain[name]
        else:
            raise HandRigError(f"BVH joint {name!r} (mapped to {link}) is not in the file; "
                               f"it has {', '.join(names[:8])}{' ...' if len(names) > 8 else ''}",
                               where=f"bones.{link}")
    fingers = [k for k in found if k != "carpus"]
    if "carpus" not in found or len(fingers) < 2:
        raise HandRigError("no hand found: expected joints such as 'RightHand', "
                           "'RightHandIndex1' (Mixamo) or 'index.proximal.R' (hand_rig); got "
                           f"{', '.join(names[:8])}{' ...' if len(names) > 8 else ''}; "
                           "give a map file", where="bvh")
    return side, found


def points_from_bones(heads, tails, found):
    """Joint-centre markers from bone heads and tails.

    Parameters
    ----------
    heads, tails : dict
        ``{joint name: array (N, 3)}`` positions per frame.
    found : dict
        ``{link: joint name}`` from :func:`resolve_map`.

    Returns
    -------
    numpy.ndarray
        Shape ``(N, 25, 3)`` in ``POINT_NAMES`` order, NaN where not mapped.
    """
    from .skeleton import POINT_NAMES

    n = len(next(iter(heads.values())))
    pts = np.full((n, len(POINT_NAMES), 3), np.nan)
    idx = {p: i for i, p in enumerate(POINT_NAMES)}
    for link in LINKS:
        name = found.get(link.name)
        if name is None:
            continue
        pts[:, idx[link.head]] = heads[name]
        if link.tail.endswith(".tip"):
            pts[:, idx[link.tail]] = tails[name]
    return pts


def bvh_text(joint_deg, side="R", frame_time=1.0 / 30.0, scale=100.0):
    """BVH text of a hand motion (Mixamo-style names), for samples and tests.

    Parameters
    ----------
    joint_deg : array_like
        Shape ``(N, 25)`` degrees.
    side : {"R", "L"}
        Hand side.
    frame_time : float
        Seconds per frame.
    scale : float
        Units per metre of the offsets (100: centimetres).

    Returns
    -------
    str
        A BVH document: root ``<Side>Hand`` with position and ``Zrotation Xrotation
        Yrotation`` channels, every link a joint with rotation channels, End Sites
        at the fingertips.
    """
    from scipy.spatial.transform import Rotation

    from .fk import link_frames

    skel = Skeleton.default(side)
    q = np.atleast_2d(np.asarray(joint_deg, dtype=np.float64))
    frames = link_frames(skel, q)
    rest = skel.rest
    world = frames[..., :3, :3] @ np.swapaxes(rest[:, :3, :3], -1, -2)
    children = {i: [] for i in range(len(LINKS))}
    for i, link in enumerate(LINKS):
        if link.parent >= 0:
            children[link.parent].append(i)
    lines = ["HIERARCHY"]
    order = []

    def emit(i, depth):
        pad = "  " * depth
        link = LINKS[i]
        name = mixamo_name(link.name, side)
        head = rest[i, :3, 3]
        off = (head - (rest[link.parent, :3, 3] if link.parent >= 0 else 0.0)) * scale
        if link.parent < 0:
            lines.append(f"ROOT {name}")
        else:
            lines.append(f"{pad}JOINT {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        if link.parent < 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition "
                         "Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        order.append(i)
        for c in children[i]:
            emit(c, depth + 1)
        if not children[i]:
            end = (skel.lengths[i] * rest[i, :3, 1]) * scale
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {q.shape[0]}", f"Frame Time: {frame_time:.6f}"]
    for f in range(q.shape[0]):
        vals = [0.0, 0.0, 0.0]
        for i in order:
            p = LINKS[i].parent
            local = world[f, i] if p < 0 else world[f, p].T @ world[f, i]
            vals += list(Rotation.from_matrix(local).as_euler("ZXY", degrees=True))
        lines.append(" ".join(f"{v:.4f}" for v in vals))
    return "\n".join(lines) + "\n"
