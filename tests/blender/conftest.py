"""Fixtures shared by the Blender tests."""

import pytest


@pytest.fixture(scope="module")
def hr(bpy_module):
    """The hand_rig Blender layer, registered for the module's tests."""
    import hand_rig

    hand_rig.register()
    yield hand_rig
    hand_rig.unregister()


@pytest.fixture
def api(hr):
    """``hand_rig.api`` with the layer registered."""
    from hand_rig import api

    return api


@pytest.fixture
def scene(bpy_module, hr):
    """An empty factory scene (extensions stay enabled), with the layer registered."""
    bpy_module.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    return bpy_module.context.scene
