"""The live solve during playback: untagged writes, skipped checks, memoised solves.

Before a frame is evaluated the handler writes the solved pose without tagging (into
the original bones and each view layer's evaluated copy), skips the structure checks
when no object, armature, action, scene or collection was tagged, and reuses the
solve of identical inputs. These tests first play a few frames (so those shortcuts
are in use), then change something and check that the next frame sees it.
"""

import json

import numpy as np
import pytest
from rig_helpers import PAPER_PINNED, as_stored, bone_angles, expected_angles, key_paper_experiment

from hand_rig.core import DOF_NAMES

pytestmark = pytest.mark.blender
bpy = pytest.importorskip("bpy")


def _rig(ob):
    from hand_rig.blender import live

    return live.rig_data(ob)


def _play(scene, frames=(1, 2, 3, 4, 5, 2, 4)):
    for f in frames:
        scene.frame_set(f)


def _assert_follows(ob, torques=None, pinned=PAPER_PINNED, strength=1.0):
    """The free DOFs hold the core solve for the bones' pinned values, in the original
    and in every view layer's evaluated pose."""
    skel, model = _rig(ob)
    got = bone_angles(ob, skel)
    want = expected_angles(model, got, pinned, torques=torques, strength=strength)
    np.testing.assert_allclose(got, as_stored(want), atol=1e-6, rtol=0)
    for vl in bpy.context.scene.view_layers:
        if vl.depsgraph is None:
            continue
        ev = ob.evaluated_get(vl.depsgraph)
        np.testing.assert_array_equal(bone_angles(ev, skel, ev.pose.bones), got)
    return got


@pytest.fixture
def keyed(scene, api):
    ob = api.add_hand()
    key_paper_experiment(api, ob)
    _play(scene)
    return ob


def test_frame_change_writes_without_tagging(keyed, scene):
    """The solved pose reaches the frame's only pass, and nothing is left tagged."""
    ob = keyed
    scene.frame_set(3)
    _assert_follows(ob)
    dg = bpy.context.view_layer.depsgraph
    assert not any(dg.id_type_updated(t) for t in ("OBJECT", "ARMATURE", "ACTION"))
    calls = []

    def spy(scene, depsgraph):
        calls.append([u.id.name for u in depsgraph.updates])

    bpy.app.handlers.depsgraph_update_post.append(spy)
    try:
        bpy.context.view_layer.update()  # nothing pending: no pass, no callback
    finally:
        bpy.app.handlers.depsgraph_update_post.remove(spy)
    assert calls == []


def test_every_view_layer_gets_the_solved_pose(keyed, scene):
    scene.view_layers.new("Second")
    for f in (2, 4, 3):  # the new layer's depsgraph is created by the first of these
        scene.frame_set(f)
        _assert_follows(keyed)
    assert all(vl.depsgraph is not None for vl in scene.view_layers)


def test_motion_paths_follow_the_solved_pose(keyed, scene):
    """Motion paths evaluate their own depsgraph: the frame-change handler re-syncs it."""
    if bpy.app.version >= (5, 0, 0):
        pytest.skip("Blender 5 computes motion paths without frame-change handlers "
                    "(docs/animator.md: bake first)")
    ob = keyed
    scene.frame_start, scene.frame_end = 1, 5
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    with bpy.context.temp_override(active_object=ob, object=ob, selected_objects=[ob]):
        bpy.ops.object.mode_set(mode="POSE")
        for pb in ob.pose.bones:
            pb.bone.select = True
        assert bpy.ops.pose.paths_calculate(display_type="RANGE", range="SCENE",
                                            bake_location="TAILS") == {"FINISHED"}
        bpy.ops.object.mode_set(mode="OBJECT")
    name = "index.distal.R"  # a follower: not keyed
    path = np.array([p.co for p in ob.pose.bones[name].motion_path.points])[:5]
    want = []
    for f in range(1, 6):
        scene.frame_set(f)
        want.append(np.array(ob.matrix_world @ ob.pose.bones[name].tail))
    assert np.ptp(want, axis=0).max() > 0.01  # it moves
    np.testing.assert_allclose(path, want, atol=1e-6)


def test_renamed_bone_is_caught_during_playback(keyed, scene):
    ob = keyed
    ob.data.bones["ring.middle.R"].name = "finger"
    scene.frame_set(3)
    assert "bone 'ring.middle.R' is missing" in ob.get("hand_rig_error", "")
    ob.data.bones["finger"].name = "ring.middle.R"
    _play(scene, (4, 3))
    assert ob.get("hand_rig_error", "") == ""
    _assert_follows(ob)


def test_edited_and_reordered_keys_are_read_at_the_next_frame(keyed, scene):
    from hand_rig.blender import anim

    ob = keyed
    skel, _ = _rig(ob)
    scene.frame_set(3)
    before = bone_angles(ob, skel)
    fcurves = anim.fcurves_of(ob)
    path = 'pose.bones["middle.proximal.R"].rotation_euler'
    fc = next(c for c in fcurves if c.data_path == path and c.array_index == 0)
    for kp in fc.keyframe_points:
        kp.co[1] *= 0.5  # tags the action: the memoised curve values are dropped
        kp.handle_left[1] *= 0.5
        kp.handle_right[1] *= 0.5
    scene.frame_set(3)
    k = DOF_NAMES.index("middle.mcp.flex")
    after = _assert_follows(ob)
    assert after[k] == pytest.approx(before[k] * 0.5, abs=1e-3)
    assert abs(after[DOF_NAMES.index("ring.mcp.flex")] -
               before[DOF_NAMES.index("ring.mcp.flex")]) > 5  # the follower moved too
    # Channels of another order and count (one removed, one re-added at the end).
    data = [(kp.co[0], kp.co[1]) for kp in fc.keyframe_points]
    fcurves.remove(fc)
    fc = fcurves.new(path, index=0)
    fc.keyframe_points.add(len(data))
    for kp, (x, y) in zip(fc.keyframe_points, data):
        kp.co = (x, y)
    fc.update()
    _play(scene, (2, 3))
    np.testing.assert_allclose(_assert_follows(ob)[k], after[k], atol=1e-3)


def test_untagged_script_writes_are_read_every_frame(keyed, scene):
    """Scripts set ID properties without tagging: each frame still reads them."""
    ob = keyed
    pb = ob.pose.bones["index.proximal.R"]
    pb["torque_flex"] = 40.0
    scene.frame_set(2)
    _assert_follows(ob, torques={"index.mcp.flex": 40.0})
    pb["torque_flex"] = 0.0
    ob.pose.bones["ring.proximal.R"]["pin_flex"] = True  # pinned where it is
    scene.frame_set(3)
    _assert_follows(ob, pinned=PAPER_PINNED + ["ring.mcp.flex"])
    ob.pose.bones["ring.proximal.R"]["pin_flex"] = False
    ob.data["hand_rig_strength"] = 0.25
    ob.data["hand_rig_pin_keyed"] = False  # a new read plan (the pin flags are keyed too)
    scene.frame_set(4)
    _assert_follows(ob, strength=0.25)
    ob.data["hand_rig_strength"] = 1.0
    ob.data["hand_rig_pin_keyed"] = True
    # A new model text (the embedded model replaced by a script): new solves.
    doc = json.loads(ob.data["hand_rig_model"])
    for dof in doc["dofs"]:
        dof["stiffness"] *= 2.0
    ob.data["hand_rig_model"] = json.dumps(doc)
    scene.frame_set(5)
    first = _assert_follows(ob)
    _play(scene, (4, 5))
    np.testing.assert_array_equal(_assert_follows(ob), first)  # memoised: the same


def test_live_off_and_edit_mode_during_playback(keyed, scene):
    ob = keyed
    skel, _ = _rig(ob)
    scene.frame_set(3)
    ob.data["hand_rig_live"] = False
    held = bone_angles(ob, skel)
    scene.frame_set(5)
    k = DOF_NAMES.index("ring.mcp.flex")
    assert bone_angles(ob, skel)[k] == held[k]  # not solved: the follower stays
    ob.data["hand_rig_live"] = True
    scene.frame_set(4)
    _assert_follows(ob)
    ob.select_set(True)
    with bpy.context.temp_override(active_object=ob, object=ob):
        bpy.context.view_layer.objects.active = ob
        bpy.ops.object.mode_set(mode="EDIT")
        scene.frame_set(2)
        assert "in Edit Mode" in ob.get("hand_rig_error", "")
        bpy.ops.object.mode_set(mode="OBJECT")
    scene.frame_set(3)
    assert ob.get("hand_rig_error", "") == ""
    _assert_follows(ob)


def test_deleting_the_skeleton_text_makes_it_a_plain_armature(keyed, scene):
    from hand_rig.blender import live

    ob = keyed
    del ob.data["hand_rig_skeleton"]  # a script, untagged, during playback
    scene.frame_set(3)
    assert ob.get("hand_rig_error", "") == ""  # not flagged: no longer a hand
    assert live.hand_objects(scene) == []
    scene.frame_set(4)
    assert live.hand_objects(scene) == []
