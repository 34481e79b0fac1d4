"""Shared pytest fixtures.

Tests under ``tests/core`` must not need Blender: ``bpy`` is imported only by the
``bpy_module`` fixture (session scoped, not autouse), and a core test that imports it
fails (see ``pytest_collection_modifyitems``). Blender tests are marked ``blender``.
"""

import importlib
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CORE_TESTS = ROOT / "tests" / "core"


@pytest.fixture(scope="session")
def bpy_module():
    """Import and return ``bpy`` (the Blender of the venv running pytest)."""
    return importlib.import_module("bpy")


def fresh_scene():
    """Reset Blender to an empty factory scene.

    ``read_factory_settings()`` would also disable extensions, so the home file is
    reloaded instead (SPEC §7).
    """
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


def _is_core(item):
    return Path(str(item.fspath)).is_relative_to(CORE_TESTS)


def pytest_collection_modifyitems(config, items):
    """Keep ``blender`` and core tests apart: core tests may not use ``bpy_module``."""
    for item in items:
        if _is_core(item):
            if "bpy_module" in getattr(item, "fixturenames", ()):
                raise pytest.UsageError(f"{item.nodeid}: tests/core must not use bpy_module")
            if item.get_closest_marker("blender"):
                raise pytest.UsageError(f"{item.nodeid}: tests/core must not be marked blender")


@pytest.fixture(autouse=True)
def _core_tests_without_bpy(request):
    """Fail a tests/core test that imports ``bpy`` (or ``mathutils``) while it runs."""
    if not _is_core(request.node):
        yield
        return
    had = {name for name in ("bpy", "mathutils") if name in sys.modules}
    yield
    leaked = {name for name in ("bpy", "mathutils") if name in sys.modules} - had
    if leaked:
        pytest.fail(f"{request.node.nodeid} imported {sorted(leaked)}; tests/core must not use bpy")
