"""The render scene: built once per process, then only pose, camera, light and colours change.

Scene contents: one hand_rig armature per side (``hand_rig.api.add_hand``, or the
user's armature from ``--blend``), its skin, one skin material, a sun, a world whose
camera-visible colour (the background) is independent of its ambient strength, and
one camera. Skin: a mesh deformed by the armature (Armature modifier) — the user's
(``--blend``), the skin built from the sample scans (``samples/scans``, the default), or,
where the samples are missing (an installed extension) or a sequence asks for another
hand size, *stand-in capsules*: one tapered cylinder per link with a vertex group of
weight 1 (the paper's rigid per-link surfaces, §4.3), built here only for rendering.

Passes (docs/pipelines.md):

``image``  PNG (RGB 8 bit) of the configured engine.
``depth``  multi-layer OpenEXR (32-bit float, uncompressed, one interleaved part) with
           ``ViewLayer.Depth.Z``:
           planar distance along the camera axis in metres (1e10 = background).
``mask``   8-bit grey PNG: ``0`` background, ``k + 1`` for link ``k`` of ``LINK_NAMES``
           (``carpus`` = 1 … ``little.distal`` = 20), rendered by a second, flat-colour
           WORKBENCH pass without anti-aliasing.

Keypoint visibility compares each keypoint's depth with the depth of the surface seen at
its pixel. Where the hand's skins are all the camera can see and their modifiers are
Armature modifiers only (the default scene, and most hand .blend files), that depth is
computed from the posed skin itself: the view layer is evaluated, the skins' deformed
triangles are projected and rasterised at the 21 keypoint pixel centres
(``core.dataset.visibility.raster_depth``) — the value Blender's depth pass holds there
(tests check both agree to 1e-5 m and give the same flags), without rendering, writing
and reading a depth image. Otherwise (other visible objects that may occlude the hand,
modifiers that differ between viewport and render, …) the depth pass is rendered and read
back at those pixels: into the ``depth`` pass's file when it is asked for, else into one
scratch file per process (in ``/dev/shm`` where there is one), overwritten by every image
and removed when the scene is garbage-collected or the process exits (a killed process's
scratch file is removed by the next scene built on the machine).
:attr:`RenderScene.visibility_source` says which (``"mesh"`` or ``"depth"``); it is fixed
when the scene is built.
"""

from __future__ import annotations

import logging
import math
import os
import tempfile
import time
import weakref
from pathlib import Path

import bpy
import numpy as np

from ..core.dataset.exr import read_exr_pixels
from ..core.dataset.visibility import (
    depth_pixels,
    keypoint_tolerance,
    pixel_centres,
    raster_depth,
    visibility,
    visible_at,
)
from ..core.errors import HandRigError
from ..core.fk import link_euler_deg
from ..core.jsonio import replacing, temp_name
from ..core.skeleton import LINK_NAMES, LINKS, Skeleton

log = logging.getLogger(__name__)

#: Name prefix of every datablock this module creates.
PREFIX = "hand_rig_render"
MASK_ATTRIBUTE = "hand_rig_link_id"
DEPTH_CHANNEL = "ViewLayer.Depth.Z"
#: Skin of the default scene: the sample scans with the optimised blend weights (no edge
#: stretched beyond 2x in a fist and no bone out of the skin; docs/skin.md), not the
#: paper's rigid ones, whose joints tear open in strong bends on camera.
SKIN_OPTIONS = {"optimise_blend": True}
#: Object types that draw nothing in a render (an empty draws only if it instances).
_NO_GEOMETRY = frozenset({"ARMATURE", "CAMERA", "LIGHT", "LIGHT_PROBE", "SPEAKER", "LATTICE",
                          "EMPTY"})
#: Seconds spent in Blender's image encoders (``save_render``) since the last reset.
ENCODE_S = [0.0]
#: Blender's PNG ``compression`` (0-100; 15 is zlib level 1) of the image and mask passes:
#: 0 is only ~0.3 ms faster per 256² image and 9x larger (docs/pipelines.md).
PNG_COMPRESSION = 15


def engine_id(engine):
    """Blender's id of an engine name (``EEVEE`` differs by version).

    Parameters
    ----------
    engine : {"WORKBENCH", "CYCLES", "EEVEE"}

    Returns
    -------
    str
    """
    if engine == "EEVEE":
        return "BLENDER_EEVEE" if bpy.app.version >= (5, 0, 0) else "BLENDER_EEVEE_NEXT"
    return {"WORKBENCH": "BLENDER_WORKBENCH", "CYCLES": "CYCLES"}[engine]


def blender_version():
    """Blender version string, e.g. ``"5.3.0"``."""
    return ".".join(str(v) for v in bpy.app.version)


def _srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def mask_grey(link_index):
    """Linear grey that the mask pass turns into the 8-bit value ``link_index + 1``."""
    return float(_srgb_to_linear((link_index + 1) / 255.0))


def _set_image_format(settings, kind):
    """PNG RGB / PNG grey / multi-layer EXR on 4.2 … 5.x (5.0 added ``media_type``)."""
    has_media = hasattr(settings, "media_type")
    if kind == "exr":
        if has_media:
            settings.media_type = "MULTI_LAYER_IMAGE"
        else:
            settings.file_format = "OPEN_EXR_MULTILAYER"
        settings.color_depth = "32"
        settings.exr_codec = "NONE"
        if hasattr(settings, "use_exr_interleave"):  # 5.x; 4.2 always writes one part
            # One interleaved part, as 4.2 writes it: faster to write than 5.x's
            # multi-part default (2.2 vs 3.5 ms at 256²) and readable by more tools.
            settings.use_exr_interleave = True
        return
    mode = "BW" if kind == "grey" else "RGB"
    if (settings.file_format == "PNG" and settings.color_mode == mode
            and settings.color_depth == "8" and settings.compression == PNG_COMPRESSION):
        return  # already set (reading is much cheaper than setting: no update callbacks)
    if has_media:
        settings.media_type = "IMAGE"
    settings.file_format = "PNG"
    settings.color_mode = mode
    settings.color_depth = "8"
    settings.compression = PNG_COMPRESSION


def _scratch_dir():
    """A RAM-backed folder for the internal depth file when there is one (Linux)."""
    shm = Path("/dev/shm")
    return str(shm) if shm.is_dir() and os.access(shm, os.W_OK) else None


#: File name prefix of the per-process depth scratch files (``PREFIX<pid>.<random>.exr``).
SCRATCH_PREFIX = ".hand_rig_depth."


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. another user's process
        return True
    return True


def remove_stale_scratch(folder=None, min_age_s=60.0):
    """Remove depth scratch files left by processes that no longer run (e.g. SIGKILLed).

    A file is removed when the process id in its name does not run here and it was not
    written for ``min_age_s`` (a live process rewrites its file for every image, so a
    process of another PID namespace sharing the folder keeps its file).

    Parameters
    ----------
    folder : str, optional
        Default: the system's temporary folder.
    min_age_s : float

    Returns
    -------
    int
        Number of files removed.
    """
    d = Path(folder or tempfile.gettempdir())
    n = 0
    now = time.time()
    try:
        found = list(d.glob(SCRATCH_PREFIX + "*.exr"))
    except OSError:
        return 0
    for f in found:
        try:
            pid = int(f.name[len(SCRATCH_PREFIX):].split(".", 1)[0])
        except ValueError:
            continue
        if pid == os.getpid() or _pid_alive(pid):
            continue
        try:
            if now - f.stat().st_mtime >= min_age_s:
                f.unlink()
                n += 1
        except OSError:
            pass
    return n


def _unlink_if_owner(path, pid):
    if os.getpid() == pid:  # not from a forked child's exit
        try:
            os.unlink(path)
        except OSError:
            pass


def _save_render(scene, path, where):
    """``save_render`` of the Render Result in the current image format (timed)."""
    t0 = time.perf_counter()
    try:
        bpy.data.images["Render Result"].save_render(str(path), scene=scene)
    except RuntimeError as exc:  # e.g. disk full, folder removed
        raise HandRigError(f"Blender could not write the image: {str(exc).strip()}",
                           where=str(where)) from None
    ENCODE_S[0] += time.perf_counter() - t0


def save_render_atomic(scene, path, kind):
    """Save the Render Result to ``path`` through a temporary file and a rename.

    Parameters
    ----------
    scene : bpy.types.Scene
    path : str or os.PathLike
    kind : {"rgb", "grey", "exr"}
    """
    _set_image_format(scene.render.image_settings, kind)
    with replacing(path, temp_name(path)) as tmp:
        _save_render(scene, tmp, path)
        try:
            size = os.path.getsize(tmp)
        except OSError:
            size = 0
        if not size:
            raise HandRigError("Blender wrote an empty file or none (disk full?)",
                               where=str(path))


def sample_scans():
    """Folder of the sample range scans (``samples/scans`` of a checkout), or None."""
    d = Path(__file__).resolve().parents[2] / "samples" / "scans"
    need = ("palmar.npz", "dorsal.npz", "skeleton.json")
    return d if all((d / n).is_file() for n in need) else None


def mirrored_placement(skeleton, side):
    """A skeleton as it is (same side) or mirrored across the sagittal plane (x -> -x).

    Parameters
    ----------
    skeleton : Skeleton
    side : str
        Wanted side.

    Returns
    -------
    Skeleton
    """
    if skeleton.side == side:
        return skeleton
    flip = np.array([-1.0, 1.0, 1.0])
    return Skeleton(side, skeleton.points * flip, skeleton.palm_normal * flip,
                    skeleton.hand_length, skeleton.hand_breadth)


def mirror_skin(skin_ob, arm_ob, skeleton):
    """Mirror a skin mesh in x and bind it to the other side's armature.

    Vertex groups ``*.R`` / ``*.L`` are renamed to ``skeleton``'s side, the face winding is
    flipped so normals point outwards again, and the Armature modifier and parent become
    ``arm_ob``.

    Parameters
    ----------
    skin_ob : bpy.types.Object
    arm_ob : bpy.types.Object
    skeleton : Skeleton
        Of ``arm_ob``.
    """
    from mathutils import Matrix

    me = skin_ob.data
    me.transform(Matrix.Diagonal((-1.0, 1.0, 1.0, 1.0)))
    me.flip_normals()
    suffix = "." + skeleton.side
    for vg in skin_ob.vertex_groups:
        if vg.name[-2:] in (".R", ".L"):
            vg.name = vg.name[:-2] + suffix
    for m in skin_ob.modifiers:
        if m.type == "ARMATURE":
            m.object = arm_ob
    skin_ob.parent = arm_ob
    skin_ob.matrix_parent_inverse = arm_ob.matrix_world.inverted()
    skin_ob.name = f"{arm_ob.name}.skin"


def find_hands(blend_path=None):
    """hand_rig armatures of the current file (after opening ``blend_path``).

    Parameters
    ----------
    blend_path : str or os.PathLike, optional
        A .blend to open first.

    Returns
    -------
    list of bpy.types.Object
    """
    from ..blender import props

    if blend_path is not None:
        p = Path(blend_path)
        if not p.is_file():
            raise HandRigError("no such .blend file", where=str(p))
        try:
            bpy.ops.wm.open_mainfile(filepath=str(p), load_ui=False)
        except RuntimeError as exc:
            raise HandRigError(f"cannot open: {str(exc).strip()}", where=str(p)) from None
    hands = [ob for ob in bpy.data.objects if props.is_hand(ob)]
    if blend_path is not None and not hands:
        raise HandRigError("has no hand_rig armature (make one with Add > Armature > Hand "
                           "Rig, or hand_rig.api.add_hand)", where=str(blend_path))
    return hands


def skins_of(arm_ob):
    """Mesh objects deformed by (an Armature modifier on) ``arm_ob``."""
    out = []
    for ob in bpy.data.objects:
        if ob.type != "MESH":
            continue
        if any(m.type == "ARMATURE" and m.object == arm_ob for m in ob.modifiers):
            out.append(ob)
    return out


def _capsule_parts(skeleton, segments=12):
    """Vertices, quads and link ids of the stand-in capsules in the armature's rest frame."""
    verts, faces, link_of_face, groups = [], [], [], []
    ang = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(ang), np.zeros_like(ang), np.sin(ang)], axis=1)
    for i, link in enumerate(LINKS):
        rest = skeleton.rest[i]
        length = float(skeleton.lengths[i])
        r = 0.5 * skeleton.link_width(link.name)
        flat = 0.55 if link.name == "carpus" else 0.85
        radius = np.array([r, 1.0, r * flat])
        # Rings along the link, overlapping the joints a little so no gap opens.
        ys = np.array([-0.35 * r, 0.0, length, length + 0.35 * r]) if link.name != "carpus" \
            else np.array([0.0, 0.3 * length, length, length + 0.2 * r])
        scales = np.array([0.55, 1.0, 0.92, 0.5])
        base = sum(len(v) for v in verts)
        local = []
        for y, s in zip(ys, scales):
            local.append(ring * radius * s + np.array([0.0, y, 0.0]))
        local = np.concatenate(local)
        world = local @ rest[:3, :3].T + rest[:3, 3]
        cap0, cap1 = len(world), len(world) + 1
        world = np.vstack([world, rest[:3, 3] + rest[:3, 1] * ys[0],
                           rest[:3, 3] + rest[:3, 1] * ys[-1]])
        verts.append(world)
        groups.append(np.full(len(world), i))
        for a in range(len(ys) - 1):
            for k in range(segments):
                k1 = (k + 1) % segments
                faces.append([base + a * segments + k, base + a * segments + k1,
                              base + (a + 1) * segments + k1, base + (a + 1) * segments + k])
                link_of_face.append(i)
        last = (len(ys) - 1) * segments
        for k in range(segments):
            k1 = (k + 1) % segments
            faces.append([base + k1, base + k, base + cap0, base + cap0])
            faces.append([base + last + k, base + last + k1, base + cap1, base + cap1])
            link_of_face += [i, i]
    return np.concatenate(verts), np.array(faces), np.array(link_of_face), np.concatenate(groups)


def build_standin_skin(arm_ob, skeleton, collection):
    """Stand-in skin: one tapered capsule per link, rigidly bound to its bone.

    Used when no scan skin fits the hand (no samples, or another hand size); one mesh with
    one vertex group (weight 1) per link and an Armature modifier, like the paper's
    per-link surfaces.

    Parameters
    ----------
    arm_ob : bpy.types.Object
        A hand_rig armature.
    skeleton : Skeleton
    collection : bpy.types.Collection

    Returns
    -------
    bpy.types.Object
    """
    verts, quads, _, vgroup = _capsule_parts(skeleton)
    mesh = bpy.data.meshes.new(f"{PREFIX}_skin_{skeleton.side}")
    # Triangles at the caps are quads with a repeated corner; emit them as triangles.
    polys = [q if q[2] != q[3] else q[:3] for q in quads.tolist()]
    loop_starts = np.cumsum([0] + [len(p) for p in polys[:-1]])
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    flat = [v for p in polys for v in p]
    mesh.loops.add(len(flat))
    mesh.loops.foreach_set("vertex_index", np.array(flat, dtype=np.int32))
    mesh.polygons.add(len(polys))
    mesh.polygons.foreach_set("loop_start", loop_starts.astype(np.int32))
    mesh.update(calc_edges=True)
    mesh.validate()
    for p in mesh.polygons:
        p.use_smooth = True
    ob = bpy.data.objects.new(f"{PREFIX}_skin_{skeleton.side}", mesh)
    collection.objects.link(ob)
    ob.parent = arm_ob
    for i, name in enumerate(skeleton.bone_names):
        vg = ob.vertex_groups.new(name=name)
        idx = np.flatnonzero(vgroup == i).tolist()
        vg.add(idx, 1.0, "REPLACE")
    mod = ob.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_ob
    return ob


def add_mask_attribute(skin_ob, skeleton):
    """Per-corner grey colour of the mask pass: one link per face.

    A vertex's link is its strongest vertex group named after a bone; a face's is the
    most common link of its vertices (the lower link index on a tie). Every corner of a
    face gets the face's grey, so the colour is constant over each face: a face between
    two link surfaces never shows an in-between grey, i.e. the id of a third link.

    Parameters
    ----------
    skin_ob : bpy.types.Object
        A mesh with one vertex group per bone of ``skeleton`` (others are ignored).
    skeleton : Skeleton
    """
    mesh = skin_ob.data
    names = {n: i for i, n in enumerate(skeleton.bone_names)}
    gmap = {vg.index: names[vg.name] for vg in skin_ob.vertex_groups if vg.name in names}
    if not gmap:
        raise HandRigError("skin mesh has no vertex group named after a hand bone (e.g. "
                           f"{skeleton.bone_names[1]!r}): the mask cannot tell the links apart",
                           where=skin_ob.name)
    link = np.zeros(len(mesh.vertices), dtype=np.int64)
    for v in mesh.vertices:
        best, w = 0, -1.0
        for g in v.groups:
            if g.group in gmap and g.weight > w:
                best, w = gmap[g.group], g.weight
        link[v.index] = best
    attr = mesh.color_attributes.get(MASK_ATTRIBUTE) or mesh.color_attributes.new(
        MASK_ATTRIBUTE, "FLOAT_COLOR", "CORNER")
    loops = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    totals = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", totals)
    face_of_loop = np.repeat(np.arange(len(totals)), totals)  # loops are stored by face
    votes = np.zeros((len(totals), len(LINK_NAMES)), dtype=np.int64)
    np.add.at(votes, (face_of_loop, link[loops]), 1)
    face_link = np.argmax(votes, axis=1)
    greys = np.array([mask_grey(k) for k in range(len(LINK_NAMES))])[face_link[face_of_loop]]
    col = np.repeat(greys[:, None], 4, axis=1)
    col[:, 3] = 1.0
    attr.data.foreach_set("color", col.astype(np.float32).ravel())
    mesh.color_attributes.active_color = attr


class RenderScene:
    """The scene of a render process (create once; :meth:`render` per image).

    Parameters
    ----------
    render : dict
        Normalised render settings (resolution, engine, samples, passes, transparent).
    sides : sequence of str
        Hands to build (default scene); ignored with ``blend``.
    blend : str or os.PathLike, optional
        A .blend holding the user's hand_rig armature(s) (and skin).
    model : PostureModel, optional
        Posture model of the built hands (default scene).
    use_scans : bool
        Default scene: skin from the sample scans (``samples/scans``, on the armature
        placed by its ``skeleton.json``); ``False``, or no samples, uses stand-in capsules.
    size : tuple of float, optional
        ``(hand_length_m, hand_breadth_m)`` of a hand built without the scans (the sample
        scans are of one 190 mm hand, so a given size implies ``use_scans=False``).

    Attributes
    ----------
    visibility_source : {"mesh", "depth"}
        Where the depth that decides keypoint visibility comes from: the posed skins
        (rasterised at the keypoint pixels), or the rendered depth pass (when other
        objects could occlude the hand; see the module doc).
    """

    def __init__(self, render, sides=("R",), blend=None, model=None, use_scans=True,
                 size=None):
        self.settings = dict(render)
        self.passes = list(render["passes"])
        hands = find_hands(blend) if blend is not None else []
        if blend is None:
            bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        self.scene = bpy.context.scene
        self.coll = self.scene.collection
        self.hands = {}
        self.skins = {}
        self.skeletons = {}
        if blend is not None:
            from ..blender.live import rig_data

            for ob in hands:
                skel, _ = rig_data(ob)
                self.hands.setdefault(skel.side, ob)
                self.skeletons.setdefault(skel.side, skel)
        else:
            scan_skin = use_scans and size is None and sample_scans() is not None
            self._size = size or (0.19, 0.085)
            for side in sides:
                self.hands[side], self.skeletons[side] = self._add_hand(side, model, scan_skin)
            if scan_skin:
                self._scan_skins()
        for side, ob in self.hands.items():
            ob.data["hand_rig_live"] = False  # we pose it; the live solve must not
            skins = skins_of(ob)
            if not skins:
                skins = [build_standin_skin(ob, self.skeletons[side], self.coll)]
                log.info("%s: no skin mesh found; using stand-in capsules", ob.name)
            for sk in skins:
                add_mask_attribute(sk, self.skeletons[side])
            self.skins[side] = skins
        self.visibility_source = self._visibility_source()
        self._tris = {}
        self._material()
        self._world()
        self._light()
        self._camera()
        self._configure()
        self._tol = {s: keypoint_tolerance(k) for s, k in self.skeletons.items()}
        self.n_rendered = 0
        self._scratch = _scratch_dir()
        self._scratch_path = None
        self._scratch_pid = None
        self._version = blender_version()
        remove_stale_scratch(self._scratch)

    # -- construction (once) ------------------------------------------------------------
    def _add_hand(self, side, model, scan_skin):
        from .. import api
        from ..blender.live import rig_data

        skeleton = None
        if scan_skin:
            skeleton = mirrored_placement(Skeleton.from_json(sample_scans() / "skeleton.json"),
                                          side)
        hand_length, hand_breadth = self._size
        ob = api.add_hand(side=side, hand_length=hand_length, hand_breadth=hand_breadth,
                          model=model, skeleton=skeleton, name=f"Hand.{side}",
                          location=(0.0, 0.0, 0.0))
        skel, _ = rig_data(ob)
        return ob, skel

    def _scan_skins(self):
        """Skin of the sample scans on one hand (issue-5 builder), mirrored for the other."""
        from ..blender import skin_ops

        scans = sample_scans()
        first = "R" if "R" in self.hands else "L"
        ctx = bpy.context
        cloud = skin_ops.import_scans(ctx, str(scans / "palmar.npz"), str(scans / "dorsal.npz"))
        tmp = None
        try:
            if first == "R":
                skin = skin_ops.build_skin_object(ctx, self.hands["R"], cloud, **SKIN_OPTIONS)
            else:  # the scans are of a right hand: build it on a temporary right armature
                tmp, _ = self._add_hand("R", None, True)
                skin = skin_ops.build_skin_object(ctx, tmp, cloud, **SKIN_OPTIONS)
                mirror_skin(skin, self.hands["L"], self.skeletons["L"])
        finally:
            me = cloud.data
            bpy.data.objects.remove(cloud)
            bpy.data.meshes.remove(me)
            if tmp is not None:  # also when the build failed: leave nothing behind
                arm = tmp.data
                bpy.data.objects.remove(tmp)
                bpy.data.armatures.remove(arm)
        if first == "R" and "L" in self.hands:
            other = skin.copy()
            other.data = skin.data.copy()
            self.coll.objects.link(other)
            mirror_skin(other, self.hands["L"], self.skeletons["L"])
        log.info("skin from the sample scans: %d vertices", len(skin.data.vertices))

    def _visibility_source(self):
        """``"mesh"`` if the skins alone decide what occludes a keypoint, else ``"depth"``."""
        skins = {sk.name_full: sk for group in self.skins.values() for sk in group}
        for sk in skins.values():
            if sk.type != "MESH" or sk.hide_viewport or any(
                    m.type != "ARMATURE" or m.show_render != m.show_viewport
                    for m in sk.modifiers):
                return "depth"  # what the view layer evaluates may differ from the render
        for ob in self.scene.objects:
            if ob.name_full in skins or ob.hide_render:
                continue
            if ob.type not in _NO_GEOMETRY or (ob.type == "EMPTY"
                                                 and ob.instance_type != "NONE"):
                return "depth"  # it may hide part of the hand
        return "mesh"

    def _material(self):
        mat = bpy.data.materials.new(f"{PREFIX}_skin")
        if bpy.app.version < (5, 0, 0):  # node trees are always on from 5.0
            mat.use_nodes = True
        bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        bsdf.inputs["Roughness"].default_value = 0.55
        self.bsdf = bsdf
        self._base_color = bsdf.inputs["Base Color"]
        self.material = mat
        for skins in self.skins.values():
            for sk in skins:
                if not sk.data.materials:
                    sk.data.materials.append(mat)
                else:
                    for i in range(len(sk.data.materials)):
                        sk.data.materials[i] = mat
        self.set_skin((0.8, 0.6, 0.5))

    def _world(self):
        world = bpy.data.worlds.new(f"{PREFIX}_world")
        if bpy.app.version < (5, 0, 0):
            world.use_nodes = True
        nt = world.node_tree
        nt.nodes.clear()
        out = nt.nodes.new("ShaderNodeOutputWorld")
        path = nt.nodes.new("ShaderNodeLightPath")
        mix = nt.nodes.new("ShaderNodeMixShader")
        amb = nt.nodes.new("ShaderNodeBackground")
        bg = nt.nodes.new("ShaderNodeBackground")
        nt.links.new(path.outputs["Is Camera Ray"], mix.inputs[0])
        nt.links.new(amb.outputs[0], mix.inputs[1])
        nt.links.new(bg.outputs[0], mix.inputs[2])
        nt.links.new(mix.outputs[0], out.inputs["Surface"])
        self.scene.world = world
        self.world_amb, self.world_bg = amb, bg
        # Constant parts, set once; set_background changes only the colour and ambient.
        bg.inputs["Strength"].default_value = 1.0
        amb.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        self._bg_color, self._amb_strength = bg.inputs["Color"], amb.inputs["Strength"]
        self.set_background((0.2, 0.2, 0.2), 0.3)

    def _light(self):
        data = bpy.data.lights.new(f"{PREFIX}_sun", "SUN")
        data.angle = math.radians(5.0)
        self.sun = bpy.data.objects.new(f"{PREFIX}_sun", data)
        self.coll.objects.link(self.sun)

    def _camera(self):
        data = bpy.data.cameras.new(f"{PREFIX}_camera")
        data.sensor_fit = "AUTO"
        data.clip_start = 0.005
        data.clip_end = 100.0
        self.camera = bpy.data.objects.new(f"{PREFIX}_camera", data)
        self.coll.objects.link(self.camera)
        self.scene.camera = self.camera

    def _configure(self):
        sc, r = self.scene, self.scene.render
        w, h = self.settings["resolution"]
        r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
        r.pixel_aspect_x = r.pixel_aspect_y = 1.0
        r.engine = engine_id(self.settings["engine"])
        r.film_transparent = self.settings["transparent"]
        r.use_file_extension = False
        r.dither_intensity = 0.0
        for attr in dir(r):  # no dates or render times in the files (reproducible bytes)
            if attr.startswith("use_stamp"):
                try:
                    setattr(r, attr, False)
                except (AttributeError, TypeError):
                    pass
        sc.view_settings.view_transform = "Standard"
        sc.view_settings.look = "None"
        sc.view_settings.exposure = 0.0
        sc.view_settings.gamma = 1.0
        # The depth pass is rendered only where it is an output or decides visibility.
        self.scene.view_layers[0].use_pass_z = ("depth" in self.passes
                                                or self.visibility_source == "depth")
        if self.settings["engine"] == "CYCLES":
            sc.cycles.device = "CPU"
            sc.cycles.samples = self.settings["samples"]
            sc.cycles.use_denoising = False
            sc.cycles.use_adaptive_sampling = False
            sc.cycles.seed = 0
            sc.cycles.max_bounces = 4
        elif self.settings["engine"] == "EEVEE":
            eevee = sc.eevee
            if hasattr(eevee, "taa_render_samples"):
                eevee.taa_render_samples = self.settings["samples"]
        disp = sc.display
        disp.shading.light = "STUDIO"
        disp.shading.color_type = "MATERIAL"
        disp.render_aa = "8"

    # -- per image -------------------------------------------------------------------------
    def set_skin(self, rgb):
        """Skin albedo (linear RGB in 0..1)."""
        col = (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)
        # Only what the engine reads (each write runs Blender's update callbacks).
        if self.settings["engine"] == "WORKBENCH":
            self.material.diffuse_color = col
        else:
            self._base_color.default_value = col

    def set_background(self, rgb, ambient):
        """Background seen by the camera (RGB) and ambient light strength."""
        bg = (float(rgb[0]), float(rgb[1]), float(rgb[2]))
        if self.settings["engine"] == "WORKBENCH":
            self.scene.world.color = bg  # its background; it has no ambient strength
        else:
            self._bg_color.default_value = (*bg, 1.0)
            self._amb_strength.default_value = float(ambient)
        self._bg = bg

    def set_light(self, matrix_world, strength):
        """Sun orientation (its -Z points at the hand) and strength."""
        from mathutils import Matrix

        self.sun.matrix_world = Matrix(np.asarray(matrix_world).tolist())
        self.sun.data.energy = float(strength)

    def set_camera(self, camera):
        """Camera matrix, lens and sensor from a core :class:`Camera`."""
        from mathutils import Matrix

        self.camera.matrix_world = Matrix(np.asarray(camera.matrix_world).tolist())
        self.camera.data.lens = camera.lens_mm
        self.camera.data.sensor_width = camera.sensor_mm
        self.camera.data.sensor_height = camera.sensor_mm

    def pose(self, side, pose, scale=None):
        """Show the hand of ``side`` (hide the others) in a 31-DOF pose.

        Parameters
        ----------
        side : str
        pose : array_like
            Shape ``(31,)`` (``POSE_DOF_NAMES``).
        scale : float, optional
            Place the hand's object at the world origin, unrotated, with this uniform
            scale (datasets: keypoints are then ``scale * FK``); ``None`` keeps the
            object's transform (sequences: keypoints use :meth:`object_matrix`).
        """
        if side not in self.hands:
            raise HandRigError(f"no {side} hand in the scene (have "
                               f"{', '.join(sorted(self.hands))})", where="side")
        for s, ob in self.hands.items():
            show = s == side
            ob.hide_render = not show
            for sk in self.skins[s]:
                sk.hide_render = not show
        ob = self.hands[side]
        skel = self.skeletons[side]
        p = np.asarray(pose, dtype=np.float64)
        eul = np.radians(link_euler_deg(skel, p[6:]))
        eul[0] = np.radians(p[3:6])
        loc = np.zeros((len(LINKS), 3))
        loc[0] = p[:3]
        names = skel.bone_names
        bones = ob.pose.bones
        if [b.name for b in bones] == list(names):
            bones.foreach_set("rotation_euler", eul.astype(np.float32).ravel())
            bones.foreach_set("location", loc.astype(np.float32).ravel())
        else:
            for i, n in enumerate(names):
                bones[n].rotation_euler = eul[i]
                bones[n].location = loc[i]
        if scale is not None:
            from mathutils import Matrix

            ob.matrix_world = Matrix.Diagonal((scale, scale, scale, 1.0))
        ob.update_tag()
        self._side = side

    def object_matrix(self, side):
        """World matrix of a hand's armature object, shape ``(4, 4)``."""
        self.scene.view_layers[0].update()
        return np.array(self.hands[side].matrix_world, dtype=np.float64)

    def render(self, paths, keypoints_world, camera, scale=1.0, projected=None):
        """Render the passes of the current state; return keypoint visibility.

        Parameters
        ----------
        paths : dict
            Pass name -> destination file (written atomically).
        keypoints_world : numpy.ndarray
            Shape ``(21, 3)``.
        camera : Camera
            The camera set with :meth:`set_camera`.
        scale : float
            Hand scale (for the visibility tolerance).
        projected : tuple of numpy.ndarray, optional
            ``camera.project(keypoints_world)`` if the caller has it already.

        Returns
        -------
        dict
            ``visible`` (21 bools), ``blender_version``, ``engine``, ``engine_s`` and
            ``encode_s`` (seconds inside Blender's render calls and image encoders).
        """
        sc = self.scene
        ENCODE_S[0] = 0.0
        uv, xyz = camera.project(keypoints_world) if projected is None else projected
        w, h = self.settings["resolution"]
        ok, row, col = depth_pixels(xyz, uv, (h, w))
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=False)
        engine_s = time.perf_counter() - t0
        if self.visibility_source == "mesh":
            # Right after the render: the render operator has evaluated the view layer,
            # so the skins' deformed meshes are ready (the update in it is then a no-op).
            seen = self.skin_depth(camera, row, col)
        if "image" in paths:
            save_render_atomic(sc, paths["image"], "rgb")
        depth_path = paths.get("depth")
        if depth_path is not None:
            save_render_atomic(sc, depth_path, "exr")
        if self.visibility_source == "depth":
            if depth_path is None:  # only we read it, right away: no temporary name needed
                depth_path = self._depth_scratch()
                _set_image_format(sc.render.image_settings, "exr")
                _save_render(sc, depth_path, depth_path)
            seen = read_exr_pixels(depth_path, DEPTH_CHANNEL, row, col)
        vis = visible_at(xyz, ok, seen, self._tol[self._side] * scale)
        if "mask" in paths:
            engine_s += self._render_mask(paths["mask"])
        self.n_rendered += 1
        return {"visible": vis.tolist(), "blender_version": self._version,
                "engine": self.settings["engine"], "engine_s": engine_s,
                "encode_s": ENCODE_S[0]}

    def skin_depth(self, camera, row, col):
        """Depth of the shown hand's posed skin at pixel centres (what the depth pass holds).

        Parameters
        ----------
        camera : Camera
            The camera set with :meth:`set_camera`.
        row, col : numpy.ndarray
            Shape ``(K,)`` pixel indices (row 0 at the top).

        Returns
        -------
        numpy.ndarray
            Shape ``(K,)`` planar depth in metres; ``inf`` where the skin does not
            cover the pixel.
        """
        vl = self.scene.view_layers[0]
        vl.update()
        depsgraph = vl.depsgraph
        to_cam = camera.extrinsics
        k = camera.K
        uvs, zs, tris, n0 = [], [], [], 0
        for sk in self.skins[self._side]:
            ev = sk.evaluated_get(depsgraph)
            me = ev.data
            n = len(me.vertices)
            co = np.empty(3 * n, dtype=np.float32)
            pos = me.attributes.get("position")
            if pos is not None and pos.data_type == "FLOAT_VECTOR" and pos.domain == "POINT":
                pos.data.foreach_get("vector", co)  # a plain copy: ~40x faster than "co"
            else:
                me.vertices.foreach_get("co", co)
            m = to_cam @ np.asarray(ev.matrix_world, dtype=np.float64)
            xyz = co.reshape(n, 3) @ m[:3, :3].T + m[:3, 3]
            z = xyz[:, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                uvs.append(xyz[:, :2] / z[:, None] * (k[0, 0], k[1, 1]) + (k[0, 2], k[1, 2]))
            zs.append(z)
            tris.append(self._triangles(sk, me) + n0)
            n0 += n
        if len(uvs) == 1:
            return raster_depth(pixel_centres(row, col), uvs[0], zs[0], tris[0])
        return raster_depth(pixel_centres(row, col), np.concatenate(uvs), np.concatenate(zs),
                            np.concatenate(tris))

    def _triangles(self, skin, mesh):
        """Vertex indices ``(F, 3)`` of an evaluated skin's triangles (cached per topology)."""
        key = (skin.name_full, len(mesh.vertices), len(mesh.polygons), len(mesh.loops))
        tris = self._tris.get(key)
        if tris is None:
            if not len(mesh.loop_triangles) and hasattr(mesh, "calc_loop_triangles"):
                mesh.calc_loop_triangles()
            tris = np.empty(3 * len(mesh.loop_triangles), dtype=np.int64)
            mesh.loop_triangles.foreach_get("vertices", tris)
            tris = self._tris[key] = tris.reshape(-1, 3)
        return tris

    def _depth_scratch(self):
        """Depth scratch file of this process (made on first use, again after a fork)."""
        pid = os.getpid()
        if self._scratch_path is None or self._scratch_pid != pid:
            fd, path = tempfile.mkstemp(prefix=f"{SCRATCH_PREFIX}{pid}.", suffix=".exr",
                                        dir=self._scratch)
            os.close(fd)
            self._scratch_path, self._scratch_pid = path, pid
            weakref.finalize(self, _unlink_if_owner, path, pid)
        return self._scratch_path

    def _render_mask(self, path):
        sc = self.scene
        r, disp = sc.render, sc.display
        saved = (r.engine, disp.shading.light, disp.shading.color_type, disp.render_aa,
                 r.film_transparent, tuple(sc.world.color))
        try:
            r.engine = "BLENDER_WORKBENCH"
            disp.shading.light = "FLAT"
            disp.shading.color_type = "VERTEX"
            disp.render_aa = "OFF"
            r.film_transparent = False
            sc.world.color = (0.0, 0.0, 0.0)
            t0 = time.perf_counter()
            bpy.ops.render.render(write_still=False)
            engine_s = time.perf_counter() - t0
            save_render_atomic(sc, path, "grey")
            return engine_s
        finally:
            (r.engine, disp.shading.light, disp.shading.color_type, disp.render_aa,
             r.film_transparent, sc.world.color) = saved

    def purge(self):
        """Remove orphan datablocks (nothing should accumulate; this makes sure).

        Returns
        -------
        int
            Number of datablocks removed.
        """
        n = bpy.data.orphans_purge(do_local_ids=True, do_linked_ids=True, do_recursive=True)
        return int(n or 0)


__all__ = ["RenderScene", "engine_id", "visibility", "keypoint_tolerance",
           "mask_grey", "find_hands", "skins_of"]
