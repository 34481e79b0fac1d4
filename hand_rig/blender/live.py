"""The live equilibrium solve: handlers that keep every hand's free joints solved.

Which handlers, and why (facts of SPEC §7; see docs/animator.md):

``frame_change_pre``
    Runs before the new frame is evaluated, so writes made here are part of that
    frame's only depsgraph pass (``frame_change_post`` writes would cost a second
    pass). Animated values are not yet those of the new frame (and are never flushed
    to the original data during ``render(animation=True)``), so every animated input
    — keyed rotations, torques, pin flags — is read by evaluating its F-curve at the
    scene's frame. Free DOFs have no F-curve, so nothing overwrites what we write.
``depsgraph_update_post``
    Interactive edits (a slider, rotating a keyed bone, a torque typed in) without a
    frame change. Inputs are read from the original data, which the active depsgraph
    keeps at the current frame's animated values. A write here makes Blender run
    one extra pass without callbacks, so it cannot re-trigger itself; writes happen
    only when a value changes. Skipped while a render runs.
``undo_post``, ``redo_post``, ``load_post``, ``render_complete``, ``render_cancel``
    Re-solve from the restored original data.

Nothing keeps PoseBone, F-curve or action references across calls; models and
skeletons are cached by their JSON text. A failure of one rig is caught, logged
once and stored on the object (``hand_rig_error``); other rigs keep working.
"""

from __future__ import annotations

import logging
import math
from array import array

import bpy
import numpy as np
from bpy.app.handlers import persistent

from ..core.errors import HandRigError
from ..core.model import PostureModel
from ..core.skeleton import DOF_NAMES, LINKS, Skeleton
from ..core.solver import pinned_solver, solve_checked, solve_prepared
from . import anim, props
from .props import DOF_SLOTS

log = logging.getLogger(__name__)

CLASSES = ()

_N = len(DOF_NAMES)
_CACHE_MAX = 32

_MODELS = {}
_SKELETONS = {}
#: Object name -> RigState; plain data only (no Blender references).
_STATE = {}
_RENDERING = [False]
#: Hands written untagged in this frame change, and the depsgraphs written (pointers).
_WRITTEN = []
_TARGETS = set()
_SUSPENDED = [0]


class suspended:
    """Context manager: no live solve inside (while a rig is being built or baked)."""

    def __enter__(self):
        _SUSPENDED[0] += 1
        return self

    def __exit__(self, *exc):
        _SUSPENDED[0] -= 1
        invalidate()  # evaluations inside ran without our checks
        return False


class RigState:
    """What the live solve remembers about one rig between calls (plain data only)."""

    __slots__ = ("result", "error", "warnings", "model_text", "model", "skel_text",
                 "skeleton", "signs", "bone_keys", "pidx", "plan_key", "plan", "checked",
                 "memo", "solved", "scale_warn", "solver",
                 "shared")

    def __init__(self):
        self.result = None
        self.error = ""
        self.warnings = ()
        self.model_text = None
        self.model = None
        self.skel_text = None
        self.skeleton = None
        self.signs = None
        self.bone_keys = None
        self.pidx = None
        self.plan_key = None
        self.plan = None
        self.checked = -1  # the _GEN[0] at which bones and plan were last checked
        self.memo = None  # (_GEN[0], plan, {frame: animated input values})
        self.solved = None  # (model, plan, signs, {inputs: (result, free values)})
        self.scale_warn = ()
        self.solver = None  # (model, pin indices, strength, PinnedSolver)
        self.shared = None  # (_GEN[0], another scene may show it)


def state(ob):
    """The :class:`RigState` of a rig object (created on first use).

    Parameters
    ----------
    ob : bpy.types.Object

    Returns
    -------
    RigState
    """
    return _state_of(ob.name_full)


def _state_of(key):
    st = _STATE.get(key)
    if st is None:
        if len(_STATE) > 4096:
            _STATE.clear()
        st = _STATE[key] = RigState()
    return st


def _cached(cache, text, parse):
    obj = cache.get(text)
    if obj is None:
        if len(cache) >= _CACHE_MAX:
            cache.clear()
        obj = cache[text] = parse(text)
    return obj


def _parse_skeleton(text):
    import json

    try:
        data = json.loads(text)
    except ValueError as exc:
        raise HandRigError(f"not valid JSON ({exc})", where=props.KEY_SKELETON) from None
    try:
        return Skeleton.from_placement(data)
    except HandRigError as exc:
        raise HandRigError(str(exc), where=props.KEY_SKELETON) from None


def rig_data(ob, st=None):
    """Skeleton and posture model embedded in a hand's armature (cached by text).

    Parameters
    ----------
    ob : bpy.types.Object
        A hand_rig armature.
    st : RigState, optional
        Its state (looked up when omitted).

    Returns
    -------
    tuple of (Skeleton, PostureModel)

    Raises
    ------
    HandRigError
        Not a hand_rig armature, or its embedded JSON is invalid.
    """
    if not props.is_hand(ob):
        what = "no object" if ob is None else f"{ob.type.lower()} object {ob.name!r}"
        raise HandRigError(f"not a hand_rig armature ({what}; create one with "
                           "Add > Armature > Hand Rig)", where=None if ob is None else ob.name)
    return _rig_data(ob.data, st or state(ob))


class _NotAHand(HandRigError):
    """The armature's skeleton text is gone (a script deleted it): no longer a hand."""


def _rig_data(arm, st):
    """:func:`rig_data` for an object already known to be a hand (its data ``arm``)."""
    skel_text = arm.get(props.KEY_SKELETON)
    model_text = arm.get(props.KEY_MODEL)
    if skel_text != st.skel_text or model_text != st.model_text:
        if skel_text is None:
            raise _NotAHand(f"not a hand_rig armature (no {props.KEY_SKELETON!r})",
                            where=arm.name)
        for key, text in ((props.KEY_SKELETON, skel_text), (props.KEY_MODEL, model_text)):
            if not isinstance(text, str):
                raise HandRigError(f"expected the embedded JSON text; got "
                                   f"{type(text).__name__}", where=f"{arm.name}[{key!r}]")
        skeleton = _cached(_SKELETONS, skel_text, _parse_skeleton)
        model = _cached(_MODELS, model_text,
                        lambda t: PostureModel.from_json_text(t, where=props.KEY_MODEL))
        # A Python list: the per-frame path avoids small numpy calls (cold caches after a
        # big mesh deform make each one cost microseconds).
        st.skeleton, st.model, st.signs = skeleton, model, skeleton.abd_signs.tolist()
        st.skel_text, st.model_text = skel_text, model_text
    return st.skeleton, st.model


def _bone_index(ob, st, skeleton):
    """Pose-bone index of every link (cached by the bone names); a missing one is an error."""
    bones = ob.pose.bones
    keys = tuple(bones.keys())
    if keys != st.bone_keys:
        st.bone_keys, st.pidx = None, None
        where = {n: i for i, n in enumerate(keys)}
        names = skeleton.bone_names
        missing = [n for n in names if n not in where]
        if missing:
            raise HandRigError(f"bone {missing[0]!r} is missing (deleted or renamed?)"
                               + (f" and {len(missing) - 1} more" if len(missing) > 1 else "")
                               + "; rebuild the hand or rename the bone back", where=ob.name)
        st.pidx = [where[n] for n in names]
        st.bone_keys = keys
    return bones, st.pidx


def _bones(ob, skeleton):
    """Pose bones in link order (fetched for this call only, never kept)."""
    bones, pidx = _bone_index(ob, state(ob), skeleton)
    return [bones[i] for i in pidx]


class _Plan:
    """How to read each DOF's inputs on one rig (indices and names only).

    Rows are split by how they are read, so the per-frame loops stay short:
    ``t_static`` ``(k, bone slot, key)``, ``t_anim`` ``(k, fcurve, bone slot, key)``,
    ``p_keyed`` ``(k, fcurve, flat)``, ``p_static`` ``(k, bone slot, key, flat)`` and
    ``p_anim`` ``(k, fcurve, bone slot, key, flat)``; ``flat`` indexes the
    ``rotation_euler`` buffer of all pose bones. ``rot_anim`` ``(fcurve, flat)``:
    animated DOF rotations that are not given for being keyed ("pin keyed channels"
    off); a frame solve reads them at the frame, as a pin flag may still give them.
    """

    __slots__ = ("rows", "dof_bones", "fc_check", "keyed", "t_static", "t_anim", "p_keyed",
                 "p_static", "p_anim", "kflat", "rot_anim", "animated", "pose_animated")


#: Pose-bone channels whose animation makes a frame change re-evaluate the pose (custom
#: properties such as the torques do not).
_TRANSFORMS = ('"].location', '"].rotation_euler', '"].rotation_quaternion',
               '"].rotation_axis_angle', '"].scale')


def _plan(ob, st, skeleton, fcurves, pin_keyed):
    """Per-DOF read plan, cached per (bones, action, curve count, pin-keyed setting)."""
    if fcurves is not None:
        ad = ob.animation_data
        key = (st.bone_keys, ad.action.as_pointer(), len(fcurves), pin_keyed)
    else:
        key = (st.bone_keys, None, 0, pin_keyed)
    if st.plan_key == key:
        return st.plan
    side = skeleton.side
    paths = {}
    for s in DOF_SLOTS:
        b = s.bone(side)
        paths[(f'pose.bones["{b}"].rotation_euler', s.axis)] = ("rot", s.k)
        paths[(f'pose.bones["{b}"]["{s.torque_key}"]', 0)] = ("torque", s.k)
        paths[(f'pose.bones["{b}"]["{s.pin_key}"]', 0)] = ("pin", s.k)
    found, check = {}, []
    pose_animated = False
    for i, fc in enumerate(fcurves or ()):
        path = fc.data_path
        hit = paths.get((path, fc.array_index))
        if not pose_animated and not fc.mute and path.startswith("pose.bones[") and \
                path.endswith(_TRANSFORMS):
            pose_animated = True
        if hit is not None:
            mute = fc.mute
            if not mute:
                found[hit] = i
            check.append((i, fc.data_path, fc.array_index, mute))
    plan = _Plan()
    dof_links = sorted({LINKS_INDEX[s.link] for s in DOF_SLOTS})
    slot_of_link = {link: j for j, link in enumerate(dof_links)}
    plan.dof_bones = [st.pidx[link] for link in dof_links]
    rows, keyed = [], []
    plan.t_static, plan.t_anim, plan.p_keyed, plan.p_static, plan.p_anim = [], [], [], [], []
    plan.rot_anim = []
    for s in DOF_SLOTS:
        link = LINKS_INDEX[s.link]
        bi = slot_of_link[link]
        flat = 3 * st.pidx[link] + s.axis
        tfc = found.get(("torque", s.k), -1)
        pfc = found.get(("pin", s.k), -1)
        rfc = found.get(("rot", s.k), -1) if pin_keyed else -1
        if not pin_keyed and ("rot", s.k) in found:
            plan.rot_anim.append((found["rot", s.k], flat))
        rows.append((s.k, s.name, bi, s.torque_key, s.pin_key, tfc, pfc, rfc, flat))
        if tfc >= 0:
            plan.t_anim.append((s.k, tfc, bi, s.torque_key))
        else:
            plan.t_static.append((s.k, bi, s.torque_key))
        if rfc >= 0:
            keyed.append(s.name)
            plan.p_keyed.append((s.k, rfc, flat))
        elif pfc >= 0:
            plan.p_anim.append((s.k, pfc, bi, s.pin_key, flat))
        else:
            plan.p_static.append((s.k, bi, s.pin_key, flat))
    plan.rows = rows
    plan.kflat = [(r[0], r[1], r[8]) for r in rows]
    plan.fc_check = check
    plan.animated = bool(found)
    plan.pose_animated = pose_animated
    plan.keyed = frozenset(keyed)
    st.plan_key, st.plan = key, plan
    return plan


def _number(value, where):
    if isinstance(value, bool):
        return float(value)
    if not isinstance(value, (int, float)):
        raise HandRigError(f"expected a number; got {value!r}", where=where)
    value = float(value)
    if not math.isfinite(value):
        raise HandRigError(f"expected a finite number; got {value!r}", where=where)
    return value


class Inputs:
    """Inputs of one solve, read from a rig.

    Attributes
    ----------
    torques : list of float
        The 25 direct torques, SPEC DOF order.
    pins : dict
        DOF name -> given angle in degrees.
    keyed : frozenset of str
        DOFs pinned because their rotation channel is animated.
    strength : float
    use_limits : bool
    rot : array.array
        ``'f'`` (float32), ``3 * n_bones``: every pose bone's ``rotation_euler`` as read.
    pin_k : tuple of int
        Indices of the pinned DOFs (the order of ``pins``).
    x : list of float
        The solver's input vector: ``torques`` with the pinned angles (degrees) in
        place, then 1.0 (:func:`hand_rig.core.solver.solve_prepared`).
    """

    __slots__ = ("torques", "keyed", "strength", "use_limits", "rot", "pin_k", "x")

    @property
    def pins(self):
        """DOF name -> given angle in degrees (built from ``pin_k`` and ``x``)."""
        x = self.x
        return {DOF_NAMES[k]: x[k] for k in self.pin_k}


def _structure(ob, st, skeleton, arm, quiet):
    """Pose bones, read plan and F-curves (a list) of a rig, checked unless ``quiet``.

    ``quiet``: no object, armature, action, scene or collection was tagged since the
    last evaluation (:func:`_quiet`), and this rig was checked since the last
    :func:`invalidate`: the bone names and F-curve channels are then as checked and
    are not compared again (renaming a bone, editing a channel and reassigning an
    action all tag). Settings and inputs, which scripts may set without tagging, are
    read every time.
    """
    pin_keyed = props.setting(arm, props.KEY_PIN_KEYED)
    plan = st.plan
    if quiet and st.checked == _GEN[0] and plan is not None and st.plan_key[3] == pin_keyed:
        return ob.pose.bones, plan, None  # F-curves fetched when needed (_animated)
    bones, _ = _bone_index(ob, st, skeleton)
    fcurves = anim.fcurves_of(ob)
    plan = _plan(ob, st, skeleton, fcurves, pin_keyed)
    # One slice fetches every curve (and below every bone) in a single call: indexing
    # the collections one item at a time costs several times more per item.
    fcl = fcurves[:] if plan.fc_check else None
    for i, path, index, mute in plan.fc_check:
        fc = fcl[i]
        if fc.data_path != path or fc.array_index != index or fc.mute != mute:
            # Channels were reordered, renamed, muted or unmuted.
            st.plan_key = None
            plan = _plan(ob, st, skeleton, fcurves, pin_keyed)
            fcl = fcurves[:] if plan.fc_check else None
            break
    st.checked = _GEN[0]
    return bones, plan, fcl


def _fcurve_list(ob, st):
    """The planned F-curves, fetched on a quiet frame (a checked frame has them).

    Raises :class:`_Stale` if they are not the planned action's any more: another
    handler changed it within a frame change (its tag was consumed there).
    """
    fcurves = anim.fcurves_of(ob)
    if fcurves is None or len(fcurves) != st.plan_key[2] or \
            ob.animation_data.action.as_pointer() != st.plan_key[1]:
        raise _Stale
    return fcurves[:]


class _Stale(Exception):
    """A quiet frame found the rig changed without a tag: solve it with every check."""


_NO_ANIMATION = ((), (), (), ())


def _evaluate(plan, fcl, frame):
    return (tuple(fcl[r[1]].evaluate(frame) for r in plan.t_anim),
            tuple(fcl[r[1]].evaluate(frame) for r in plan.p_keyed),
            tuple(fcl[r[1]].evaluate(frame) for r in plan.p_anim),
            tuple(fcl[r[0]].evaluate(frame) for r in plan.rot_anim))


def _animated(ob, st, plan, fcl, frame, quiet):
    """Animated inputs at ``frame``, in plan order.

    Four tuples: torques, keyed angles, pin flags, other animated rotations.
    On quiet frames (the handler's, see :func:`_structure`) they are memoised per
    frame until the next :func:`invalidate` (any tag of an action or object
    invalidates; keyframe edits tag their action), so a playback loop evaluates each
    F-curve once per frame, not once per pass. Other callers (the API, a bake)
    evaluate the curves every time.
    """
    if not plan.animated:
        return _NO_ANIMATION
    if not quiet:
        return _evaluate(plan, fcl, frame)  # a checked frame: _structure fetched them
    memo = st.memo
    if memo is None or memo[0] != _GEN[0] or memo[1] is not plan:
        memo = st.memo = (_GEN[0], plan, {})
    vals = memo[2].get(frame)
    if vals is None:
        if fcl is None:
            fcl = _fcurve_list(ob, st)
        vals = _evaluate(plan, fcl, frame)
        if len(memo[2]) >= 4096:
            memo[2].clear()
        memo[2][frame] = vals
    return vals


def _gather(ob, st, skeleton, frame, arm=None, quiet=False):
    """Read a rig's inputs: ``(Inputs, pose bones)`` (the bones for this call only)."""
    if arm is None:
        arm = ob.data
    bones, plan, fcl = _structure(ob, st, skeleton, arm, quiet)
    rot = array("f", bytes(12 * len(st.bone_keys)))  # the bones just checked or as checked
    bones.foreach_get("rotation_euler", rot)
    allb = bones[:]
    dbs = [allb[i] for i in plan.dof_bones]
    torques = [0.0] * _N
    pin_k, pin_v = [], []
    if frame is not None:
        tv, kv, av, rv = _animated(ob, st, plan, fcl, frame, quiet)
        for r, v in zip(plan.rot_anim, rv):
            rot[r[1]] = v  # the pose at this frame, where a pin flag gives it
    try:
        # Fast path; anything unusual (missing or non-numeric property) is re-read
        # below by _slow_inputs, which names the offending property.
        for k, bi, key in plan.t_static:
            torques[k] = dbs[bi][key]
        if frame is None:
            for k, _fc, bi, key in plan.t_anim:
                torques[k] = dbs[bi][key]
            for k, _fc, flat in plan.p_keyed:
                pin_k.append(k)
                pin_v.append(rot[flat])
            p_rows = plan.p_static + [(k, bi, key, flat) for k, _, bi, key, flat in plan.p_anim]
        else:
            for r, v in zip(plan.t_anim, tv):
                torques[r[0]] = v
            for r, v in zip(plan.p_keyed, kv):
                pin_k.append(r[0])
                pin_v.append(v)
            for r, v in zip(plan.p_anim, av):
                if v >= 0.5:
                    pin_k.append(r[0])
                    pin_v.append(rot[r[4]])
            p_rows = plan.p_static
        for k, bi, key, flat in p_rows:
            p = dbs[bi][key]
            if p is True or (p is not False and _pin_flag(p, dbs[bi].name, key)):
                pin_k.append(k)
                pin_v.append(rot[flat])
        total = sum(torques)  # TypeError for text; inf/nan if any is not finite
        if not math.isfinite(total):
            raise ValueError
    except (KeyError, TypeError, ValueError):
        if fcl is None and frame is not None and plan.animated:
            fcl = _fcurve_list(ob, st)
        torques, pin_k, pin_v = _slow_inputs(plan, dbs, fcl, rot, frame)
    signs = st.signs
    x = list(torques)
    for k, v in zip(pin_k, pin_v):
        x[k] = math.degrees(v) * signs[k]
    x.append(1.0)
    inp = Inputs()
    inp.torques, inp.keyed, inp.rot, inp.pin_k, inp.x = torques, plan.keyed, rot, \
        tuple(pin_k), x
    strength = arm.get(props.KEY_STRENGTH, 1.0)
    if type(strength) is not float:
        strength = _number(strength, f"{arm.name}[{props.KEY_STRENGTH!r}]")
    if not (strength >= 0 and math.isfinite(strength)):
        raise HandRigError(f"must be >= 0; got {strength:g}",
                           where=f"{arm.name}[{props.KEY_STRENGTH!r}]")
    inp.strength = strength
    inp.use_limits = props.setting(arm, props.KEY_USE_LIMITS)
    return inp, allb


def _pin_flag(value, bone, key):
    return _number(value, f"{bone}[{key!r}]") >= 0.5


def _slow_inputs(plan, dbs, fcurves, rot, frame):
    """Read every input one by one with full checks (errors name the property)."""
    torques = [0.0] * _N
    pin_k, pin_v = [], []
    animated = frame is not None
    for k, _name, bi, tkey, pkey, tfc, pfc, rfc, flat in plan.rows:
        pb = dbs[bi]
        t = fcurves[tfc].evaluate(frame) if (animated and tfc >= 0) else pb.get(tkey, 0.0)
        torques[k] = _number(t, f"{pb.name}[{tkey!r}]")
        if rfc >= 0:
            pin_k.append(k)
            pin_v.append(fcurves[rfc].evaluate(frame) if animated else rot[flat])
            continue
        p = fcurves[pfc].evaluate(frame) if (animated and pfc >= 0) else pb.get(pkey, False)
        if _pin_flag(p, pb.name, pkey):
            pin_k.append(k)
            pin_v.append(rot[flat])
    return torques, pin_k, pin_v


def read_inputs(ob, frame=None):
    """Torques, pins and settings of a rig, at ``frame`` or as currently set.

    Parameters
    ----------
    ob : bpy.types.Object
        A hand_rig armature.
    frame : float, optional
        Evaluate animated inputs at this frame (F-curves); ``None`` reads the current
        values of the original data.

    Returns
    -------
    Inputs
    """
    skeleton, _ = rig_data(ob)
    return _gather(ob, state(ob), skeleton, frame)[0]


LINKS_INDEX = {link.name: i for i, link in enumerate(LINKS)}


def _check_object(ob, write=True):
    if ob.mode == "EDIT":
        raise HandRigError("in Edit Mode: live solve paused until you leave it", where=ob.name)
    if write and ob.library is not None:
        raise HandRigError("linked from a library, so its pose cannot be written; make a "
                           "library override (Object > Library Override > Make) to pose it",
                           where=ob.name_full)


def _scale_warnings(ob):
    sc = ob.scale
    x, y, z = sc
    if x == 0.0 or y == 0.0 or z == 0.0:
        return (f"{ob.name}: object scale {tuple(round(v, 6) for v in sc)} has a zero "
                "component: the hand is flattened (the solve is unaffected)",)
    if x * y * z < 0:
        return (f"{ob.name}: negative object scale mirrors the hand: a "
                f"{'right' if '.R' in ob.pose.bones[0].name else 'left'} hand looks like the "
                "other side (build the other side with side='L'/'R' instead)",)
    return ()


def solve_rig(ob, frame=None, write=True):
    """Solve one rig's equilibrium and write its free DOFs (only when they change).

    Parameters
    ----------
    ob : bpy.types.Object
        A hand_rig armature.
    frame : float, optional
        Evaluate animated inputs at this frame; ``None`` uses current values.
    write : bool
        Write the free DOFs' rotations to the pose bones.

    Returns
    -------
    PostureResult

    Raises
    ------
    HandRigError
        Bad rig data or inputs (named).
    """
    skeleton, model = rig_data(ob)
    return _solve(ob, ob.data, state(ob), skeleton, model, frame, write)


def _solve(ob, arm, st, skeleton, model, frame, write, targets=None, quiet=False,
           name=None):
    """:func:`solve_rig` for a hand whose data and state the caller has fetched.

    ``targets``, ``name``: see :func:`_write`; ``quiet``: see :func:`_structure`. A quiet
    frame solve (the handler's, during playback) reuses the result of identical
    inputs (:func:`_memo_solve`) and the last object-scale warning (scale edits tag).
    """
    checked = quiet and st.checked == _GEN[0]
    if not checked:
        _check_object(ob, write)  # entering Edit Mode tags the object: not quiet then
    inp, allb = _gather(ob, st, skeleton, frame, arm, quiet)
    free = None
    if not math.isfinite(sum(inp.x)):  # a pinned angle is not: the full entry names it
        res = solve_checked(model, inp.torques, inp.pins, inp.use_limits, inp.strength)
    elif quiet:
        res, free = _memo_solve(st, model, inp)
    else:
        # The inputs are checked by _gather: the solver's lean entry skips re-checking
        # them (same result as model.solve, bit for bit).
        res = _solve_prepared(st, model, inp)
    if write:
        if targets is not None and (not st.plan.pose_animated or _shared(ob, st)):
            # Untagged writes need the frame's pass to re-evaluate this pose (it does when a
            # bone transform is animated) and only this scene's depsgraphs to show it.
            targets = None
        _write(ob, st, inp, res, targets, allb, free, quiet, name)
    st.result = res
    if not checked:
        st.scale_warn = _scale_warnings(ob)
    warn = st.scale_warn
    st.warnings = tuple(res.warnings) + warn if (res.warnings or warn) else ()
    return res


def _shared(ob, st):
    """Whether another scene may show this hand (then its writes are tagged).

    Another scene can show it by linking the object, instancing one of its collections
    or using this scene as its background set; rather than follow each of those, any
    second scene in the file counts. Checked once per generation (adding a scene and
    linking, instancing or setting a background set all tag).
    """
    hit = st.shared
    if hit is None or hit[0] != _GEN[0]:
        hit = st.shared = (_GEN[0], len(bpy.data.scenes) > 1)
    return hit[1]


def _solve_prepared(st, model, inp):
    """``solve_prepared`` of ``inp`` with the core's solver for its pin set and strength.

    The last solver used is kept on ``st``.
    """
    hit = st.solver
    if hit is not None and hit[0] is model and hit[1] == inp.pin_k and hit[2] == inp.strength:
        solver = hit[3]
    else:
        solver = pinned_solver(model, frozenset(DOF_NAMES[k] for k in inp.pin_k),
                               inp.strength)
        st.solver = (model, inp.pin_k, inp.strength, solver)
    return solve_prepared(model, solver, inp.x, inp.use_limits, inp.strength)


def _free_values(st, inp, angles_deg):
    """``(flat index, radians)`` of the free DOFs: what :func:`_write` puts in the pose."""
    pinned, signs = inp.pin_k, st.signs
    angles = angles_deg.tolist()
    return [(flat, math.radians(angles[k] * signs[k])) for k, _name, flat in st.plan.kflat
            if k not in pinned]


def _memo_solve(st, model, inp):
    """The solve of ``inp`` and its free values, memoised on exact inputs.

    Per model, read plan (bone indices) and skeleton side (signs).

    A playback loop revisits the same inputs every pass; the solve is a pure function
    of them, so a hit returns the same result (its angles made read-only).
    """
    memo = st.solved
    if memo is None or memo[0] is not model or memo[1] is not st.plan or \
            memo[2] is not st.signs:
        # The free values hold the plan's bone indices and the side's signs.
        memo = st.solved = (model, st.plan, st.signs, {})
    key = (inp.pin_k, tuple(inp.x), inp.use_limits, inp.strength)
    hit = memo[3].get(key)
    if hit is None:
        res = _solve_prepared(st, model, inp)
        res.angles.flags.writeable = False
        hit = (res, _free_values(st, inp, res.angles))
        if len(memo[3]) >= 4096:
            memo[3].clear()
        memo[3][key] = hit
    return hit


def _write(ob, st, inp, res, targets, allb, free=None, quiet=False, name=None):
    """Write the free DOFs' Euler angles, only if one of them changes.

    ``targets`` is ``None`` for a tagged write: the object is tagged and every
    depsgraph re-syncs it from the original (an extra pass when evaluation is over).
    Before a frame is evaluated (``frame_change_pre``), ``targets`` lists the
    depsgraphs of the scene's view layers: the original bones are then written
    without tagging, and each depsgraph's evaluated copy directly, so the frame's
    only pass uses the solved pose without re-copying the object. Depsgraphs not
    listed (motion paths, a render) are caught by :func:`on_frame_change_post`.
    ``allb``: the pose bones (this call's); ``free``: :func:`_free_values` if known;
    ``quiet``: nothing tagged (the evaluated pose has the original's bones); ``name``:
    the object's ``name_full`` if known.
    """
    old = inp.rot
    new = array("f", old)
    for flat, v in free if free is not None else _free_values(st, inp, res.angles):
        new[flat] = v  # rounded to float32 here
    if new == old:
        return
    if targets is None:
        ob.pose.bones.foreach_set("rotation_euler", new)
        # A plain tag: a TIME tag re-syncs the rotations but does not re-evaluate the
        # pose of a hand without bone animation.
        ob.update_tag()
        return
    # One bone's array at a time: this write does not tag (the collection's does).
    for i in st.plan.dof_bones:
        j = 3 * i
        if new[j] != old[j] or new[j + 1] != old[j + 1] or new[j + 2] != old[j + 2]:
            allb[i].path_resolve("rotation_euler", False).foreach_set(new[j:j + 3])
    n = len(allb)
    for dg in targets:
        ev = ob.evaluated_get(dg)
        if ev == ob:
            continue  # not in that depsgraph yet: it copies the original when it is
        pose = ev.pose
        if pose is None or (not quiet and len(pose.bones) != n):
            ob.update_tag()  # no evaluated pose yet, or an outdated one: re-sync
            return
        pose.bones.foreach_set("rotation_euler", new)
    _WRITTEN.append(name or ob.name_full)


def angles_of(ob):
    """Current anatomical angles of a rig's 25 DOFs, read from its pose bones.

    Parameters
    ----------
    ob : bpy.types.Object
        A hand_rig armature.

    Returns
    -------
    numpy.ndarray
        Shape ``(25,)``, degrees.
    """
    skeleton, _ = rig_data(ob)
    st = state(ob)
    bones, pidx = _bone_index(ob, st, skeleton)
    rot = np.empty(3 * len(bones), dtype=np.float32)
    bones.foreach_get("rotation_euler", rot)
    flat = [3 * pidx[LINKS_INDEX[s.link]] + s.axis for s in DOF_SLOTS]
    return np.degrees(rot[flat].astype(np.float64)) * np.array(st.signs)


def _flag(ob, message):
    st = state(ob)
    if st.error != message:
        st.error = message
        if message:
            log.warning("hand_rig live solve: %s", message)
    try:
        if ob.get(props.KEY_ERROR, "") != message:
            ob[props.KEY_ERROR] = message
    except (AttributeError, TypeError, RuntimeError):
        pass  # linked / read-only data: the message stays in the log and the state


_HANDS = {}


def forget_scene_cache():
    """Forget which objects of each scene are hands (call after adding or removing one)."""
    _HANDS.clear()
    invalidate()


def hand_objects(scene):
    """The hand_rig armature objects of ``scene``.

    The scan of ``scene.objects`` is cached (a scene may hold thousands of objects and
    this runs every frame); the cache is dropped on every interactive depsgraph update,
    undo, load, and when the number of objects or armatures changes.

    Parameters
    ----------
    scene : bpy.types.Scene

    Returns
    -------
    list of bpy.types.Object
        Fetched for this call only.
    """
    objects = scene.objects
    hit = _HANDS.get(scene.name_full)
    key = (len(objects), len(bpy.data.armatures))
    if hit is not None and hit[0] == key:
        out = [objects.get(name) for name in hit[1]]
        # (A local and a linked object may share a name: name_full tells them apart.)
        if None not in out and all(props.is_hand(ob) and ob.name_full == full
                                   for ob, full in zip(out, hit[3])):
            return out
    out = [ob for ob in objects if ob.type == "ARMATURE" and ob.data is not None
           and props.KEY_SKELETON in ob.data]
    if len(_HANDS) > 64:
        _HANDS.clear()
    _HANDS[scene.name_full] = (key, [ob.name for ob in out], _GEN[0],
                               [ob.name_full for ob in out],
                               [(ob.name, ob.library.filepath if ob.library else None)
                                for ob in out])
    return out


def _hands(scene, quiet):
    """``(object, armature, name_full)`` of every hand of ``scene`` (this call's).

    ``quiet`` (see :func:`_structure`): the list checked in this generation is
    fetched by name without checking it again.
    """
    if quiet:
        hit = _HANDS.get(scene.name_full)
        if hit is not None and hit[2] == _GEN[0]:
            objects = bpy.data.objects  # looked up by (name, library): names may repeat
            out = []
            for key, full in zip(hit[4], hit[3]):
                ob = objects.get(key)
                if ob is None:
                    break
                out.append((ob, ob.data, full))
            else:
                return out
    return [(ob, ob.data, ob.name_full) for ob in hand_objects(scene)]


#: Generation of the structure checks: :func:`invalidate` makes every rig check again.
_GEN = [0]

#: ID types whose tagging may change a rig's structure (bones, channels, hand list).
_STRUCT_TYPES = ("OBJECT", "ARMATURE", "ACTION", "SCENE", "COLLECTION")


def invalidate():
    """Make the next solve of every rig check its bones, channels and the hand list."""
    _GEN[0] += 1


def _quiet(targets):
    """Whether no ID of :data:`_STRUCT_TYPES` was tagged in ``targets``.

    ``Depsgraph.id_type_updated`` tells it, since each depsgraph's last evaluation. A
    script's ID-property writes do not tag: those are read on every solve.
    """
    if not targets:
        return False
    for dg in targets:
        if any(map(dg.id_type_updated, _STRUCT_TYPES)):
            return False
    return True


def solve_all(scene, frame=None, targets=None):
    """Solve every live hand of ``scene``; failures are contained per rig.

    Parameters
    ----------
    scene : bpy.types.Scene
    frame : float, optional
        As for :func:`solve_rig`.
    targets : list of bpy.types.Depsgraph, optional
        Only before a frame is evaluated: write untagged, into these depsgraphs'
        evaluated copies as well (see :func:`_write`). ``None``: tagged writes.

    Returns
    -------
    int
        Number of rigs solved.
    """
    n = 0
    if _SUSPENDED[0]:
        return n
    quiet = _quiet(targets)
    if not quiet:
        invalidate()
    for ob, arm, name in _hands(scene, quiet):  # each checked to be a hand
        if not props.setting(arm, props.KEY_LIVE):
            continue
        try:
            st = _state_of(name)
            skeleton, model = _rig_data(arm, st)
            try:
                _solve(ob, arm, st, skeleton, model, frame, True, targets, quiet, name)
            except (_Stale, IndexError):
                if not quiet:
                    raise
                # Changed within a frame change by another handler (its tag was consumed
                # there): check everything again.
                invalidate()
                quiet = False
                _solve(ob, arm, st, skeleton, model, frame, True, targets, False, name)
        except _NotAHand:
            invalidate()  # its skeleton text was deleted: rescan at the next solve
            continue
        except HandRigError as exc:
            _flag(ob, str(exc))
            continue
        except Exception as exc:  # contain anything else: Blender must keep running
            log.exception("hand_rig live solve failed for %r", ob.name)
            _flag(ob, f"{ob.name}: internal error: {type(exc).__name__}: {exc}")
            continue
        if not (quiet and st.error == ""):
            _flag(ob, "")
        n += 1
    return n


def _scene_of(args):
    # bpy.types.Scene looked up once: each lookup goes through bpy.types' attribute hook
    # (about 10 us on the cold caches a frame change starts with).
    scene_type = _SCENE_TYPE[0]
    if scene_type is None:
        scene_type = _SCENE_TYPE[0] = bpy.types.Scene
    scene = args[0] if args and isinstance(args[0], scene_type) else None
    return scene or bpy.context.scene


_SCENE_TYPE = [None]


def _contained(func):
    """A handler that never raises into Blender (failures are logged)."""
    import functools

    @functools.wraps(func)
    def wrapper(*args):
        try:
            func(*args)
        except Exception:
            log.exception("hand_rig handler %s failed", func.__name__)

    return wrapper


@persistent
@_contained
def on_frame_change_pre(*args):
    """Solve at the new frame before it is evaluated (handler)."""
    scene = _scene_of(args)
    _WRITTEN.clear()
    _TARGETS.clear()
    if scene is None:
        return
    targets = None
    if not _RENDERING[0]:
        # The depsgraphs this frame change will evaluate (one per view layer that has
        # one); a render's own depsgraph is not among them: renders write tagged.
        targets = [dg for dg in (vl.depsgraph for vl in scene.view_layers[:]) if dg is not None]
        _TARGETS.update(dg.as_pointer() for dg in targets)
    solve_all(scene, scene.frame_current + scene.frame_subframe, targets)


@persistent
@_contained
def on_frame_change_post(*args):
    """Re-sync hands written untagged if a depsgraph we did not write was evaluated.

    A frame change of a depsgraph :func:`on_frame_change_pre` did not know of (motion
    paths, baking tools) evaluated the stale evaluated copy: tagging now makes
    Blender's second pass of that frame copy the solved originals (handler).
    """
    if not _WRITTEN:
        return
    depsgraph = args[1] if len(args) > 1 else None
    if depsgraph is None or depsgraph.as_pointer() not in _TARGETS:
        scene = _scene_of(args)
        objects = scene.objects if scene is not None else ()
        for name in _WRITTEN:
            ob = objects.get(name) if objects else None
            if ob is not None:
                ob.update_tag()
    _WRITTEN.clear()
    _TARGETS.clear()


@persistent
@_contained
def on_depsgraph_update_post(*args):
    """Re-solve after an interactive edit (handler)."""
    if _RENDERING[0]:
        return
    depsgraph = args[1] if len(args) > 1 else None
    if depsgraph is not None and depsgraph.mode == "RENDER":
        return
    scene = _scene_of(args)
    if scene is None:
        return
    if depsgraph is not None:
        relevant = False
        for u in depsgraph.updates:
            idt = u.id
            if isinstance(idt, (bpy.types.Object, bpy.types.Armature, bpy.types.Action,
                                bpy.types.Scene)):
                relevant = True
                break
        if not relevant:
            return
    forget_scene_cache()
    solve_all(scene)


@persistent
@_contained
def on_restore(*args):
    """Re-solve from restored data after undo, redo, load or a render (handler)."""
    _RENDERING[0] = False
    forget_scene_cache()
    scene = bpy.context.scene
    if scene is not None:
        solve_all(scene)


@persistent
def on_render_init(*args):
    """Pause interactive solves while a render runs (handler)."""
    _RENDERING[0] = True
    invalidate()


@persistent
def on_load_pre(*args):
    """Forget per-object state of the previous file (handler)."""
    _STATE.clear()
    forget_scene_cache()


_HANDLERS = (
    ("frame_change_pre", on_frame_change_pre),
    ("frame_change_post", on_frame_change_post),
    ("depsgraph_update_post", on_depsgraph_update_post),
    ("undo_post", on_restore),
    ("redo_post", on_restore),
    ("load_post", on_restore),
    ("load_pre", on_load_pre),
    ("render_init", on_render_init),
    ("render_complete", on_restore),
    ("render_cancel", on_restore),
)


def _remove_ours(lst, func):
    # Identity after a reload of the module differs: match by qualified name.
    for h in list(lst):
        if getattr(h, "__qualname__", None) == func.__qualname__ and \
                getattr(h, "__module__", "").endswith("hand_rig.blender.live"):
            lst.remove(h)


def register_extra():
    """Install the handlers (once, even if registered twice)."""
    invalidate()
    for name, func in _HANDLERS:
        lst = getattr(bpy.app.handlers, name)
        _remove_ours(lst, func)
        lst.append(func)
    if not _ATEXIT[0]:
        # bpy 4.2 as a Python module crashes at interpreter exit while Python handlers
        # or classes are registered; atexit runs this before bpy's exit hook (LIFO).
        import atexit

        atexit.register(_remove_at_exit)
        _ATEXIT[0] = True
    _ATEXIT[1] = True


#: [atexit hook installed, layer registered]
_ATEXIT = [False, False]


def _remove_at_exit():
    # bpy 4.2 as a module segfaults at exit while Python classes, menu entries or
    # handlers are registered: if the layer is still registered, take it all down.
    if not _ATEXIT[1]:
        return
    try:
        # Enabled as an add-on / extension, Blender's own exit disables it: leave it be.
        root = __name__.rsplit(".blender.", 1)[0]
        if bpy.context.preferences.addons.get(root) is not None:
            return
    except Exception:
        pass
    try:
        from .. import blender as layer

        for mod in reversed(layer._modules()):
            try:
                if hasattr(mod, "unregister_extra"):
                    mod.unregister_extra()
            except Exception:
                pass
            for cls in reversed(getattr(mod, "CLASSES", ())):
                try:
                    bpy.utils.unregister_class(cls)
                except Exception:
                    pass
    except Exception:  # interpreter shutting down: best effort
        pass


def unregister_extra():
    """Remove the handlers."""
    for name, func in _HANDLERS:
        _remove_ours(getattr(bpy.app.handlers, name), func)
    _STATE.clear()
    _ATEXIT[1] = False
