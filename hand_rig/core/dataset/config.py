"""Dataset configuration: the documented distributions of ``python -m hand_rig dataset``.

Every field is optional; :func:`parse_config` fills in the defaults below and
returns the normalised document, whose canonical JSON is hashed
(:func:`config_hash`) and recorded in every annotation. Ranges ``[a, b]`` are
sampled uniformly unless the field's doc says otherwise; a single number is a fixed
value. See docs/pipelines.md for the meaning of each field.
"""

from __future__ import annotations

import copy
import hashlib
import json

from ..errors import HandRigError
from ..jsonio import read_json
from . import _check as ck
from .camera import CAMERA_ORIGINS, CAMERA_PRESETS

CONFIG_FORMAT = "hand_rig.dataset_config"
CONFIG_VERSION = 1

#: Fitzpatrick-like skin palette (linear-ish sRGB albedo), light to dark.
SKIN_TONES = ([0.93, 0.76, 0.65], [0.87, 0.66, 0.53], [0.78, 0.56, 0.42],
              [0.64, 0.44, 0.31], [0.45, 0.30, 0.20], [0.30, 0.20, 0.14])
#: Nail plates over the nail bed (albedo): pink, pale pink, beige, rosy and one painted red.
NAIL_TONES = ([0.86, 0.62, 0.60], [0.92, 0.78, 0.74], [0.80, 0.66, 0.55],
              [0.88, 0.70, 0.66], [0.70, 0.10, 0.15])
#: Presets (top-level ``preset``): ``realistic`` (the default) renders the look of
#: docs/appearance.md; ``flat`` keeps the plain look of earlier versions (WORKBENCH, one
#: skin colour, a flat background, no environment) for fast smoke runs.
PRESETS = ("realistic", "flat")
#: Skin shaders: ``realistic`` (subsurface scattering, nails, creases, paler palm,
#: surface detail) or ``flat`` (one colour).
SHADERS = ("realistic", "flat")
#: What the camera sees behind the hand.
BACKGROUND_KINDS = ("environment", "photos", "color")
#: The HDR environments Blender ships in its data files (``studiolights/world``).
BUNDLED = "bundled"

DEFAULTS = {
    "preset": "realistic",
    "render": {"resolution": [256, 256], "engine": "CYCLES", "samples": 8,
               "passes": ["image", "mask"], "transparent": False, "denoise": True},
    "model": None,
    "sides": ["R", "L"],
    "hand_scale": [0.85, 1.15],
    "posture": {"grip": [-0.3, 0.0], "grip_flex_deg": 70.0, "flex_sigma_deg": 15.0,
                "abd_sigma_deg": 8.0, "pins": [0, 3], "strength": 1.0, "use_limits": True,
                "avoid_contact": True},
    "camera": {"preset": "third_person", "sensor_mm": 36.0,
               **CAMERA_PRESETS["third_person"]},
    "light": {"azimuth_offset_deg": [-70.0, 70.0], "elevation_deg": [10.0, 70.0],
              "strength": [0.0, 3.0], "ambient": [0.15, 0.5]},
    "lighting": {"hdri": [BUNDLED], "strength": [0.6, 1.5], "rotation_deg": [-180.0, 180.0],
                 "pitch_deg": [-30.0, 30.0], "exposure_ev": [-0.5, 0.5]},
    "skin": {"shader": "realistic", "tones": [list(t) for t in SKIN_TONES], "jitter": 0.03,
             "palm_lightness": [0.25, 0.5], "detail": [0.6, 1.4], "crease_depth": [0.15, 0.35],
             "roughness": [0.4, 0.6], "subsurface_mm": [2.0, 4.0],
             "nail_tones": [list(t) for t in NAIL_TONES], "nail_jitter": 0.04},
    "background": {"kind": "environment", "photos": None, "photo_zoom": [1.0, 1.6],
                   "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 1.0]},
    "distractors": {"count": [0, 0], "size_m": [0.02, 0.08], "distance_m": [0.08, 0.25]},
    "recycle_every": 500,
}

#: What ``"preset": "flat"`` changes in :data:`DEFAULTS` (fields given in the file still
#: override it): the look of hand_rig 0.x datasets.
FLAT = {"render": {"engine": "WORKBENCH", "denoise": False},
        "light": {"strength": [2.0, 5.0]},
        "lighting": {"hdri": []},
        "skin": {"shader": "flat"},
        "background": {"kind": "color"}}

_TOP = ("format", "version", "description") + tuple(DEFAULTS)


def load_config(path):
    """Read and validate a dataset config file (``None`` = all defaults).

    Parameters
    ----------
    path : str or os.PathLike or None

    Returns
    -------
    dict
        The normalised config.
    """
    if path is None:
        return parse_config({})
    data = read_json(path)
    try:
        return parse_config(data)
    except HandRigError as exc:
        raise HandRigError(str(exc), where=str(path)) from None


def parse_config(data):
    """Validate a config document and fill in the defaults.

    Parameters
    ----------
    data : dict

    Returns
    -------
    dict
        Normalised config (every field present, ranges as ``[a, b]``).
    """
    ck.obj(data, "config")
    ck.no_unknown(data, _TOP, "config")
    if "format" in data and data["format"] != CONFIG_FORMAT:
        raise HandRigError(f"must be {CONFIG_FORMAT!r}; got {data['format']!r}", where="format")
    if "version" in data and data["version"] != CONFIG_VERSION:
        raise HandRigError(f"unsupported version {data['version']!r}; this hand_rig reads "
                           f"version {CONFIG_VERSION}", where="version")
    preset = data.get("preset", DEFAULTS["preset"])
    if preset not in PRESETS:
        raise HandRigError(f"unknown preset {preset!r}; expected one of {', '.join(PRESETS)}",
                           where="preset")
    d = copy.deepcopy(DEFAULTS)
    if preset == "flat":
        for key, block in FLAT.items():
            d[key].update(copy.deepcopy(block))
    if "camera" in data:
        cam = ck.obj(data["camera"], "camera")
        name = cam.get("preset", "third_person")
        if name not in CAMERA_PRESETS:
            raise HandRigError(f"unknown camera preset {name!r}; expected one of "
                               f"{', '.join(CAMERA_PRESETS)}", where="camera.preset")
        d["camera"].update(copy.deepcopy(CAMERA_PRESETS[name]))
    for key in ("render", "posture", "camera", "light", "lighting", "skin", "background",
                "distractors"):
        if key in data:
            block = ck.obj(data[key], key)
            if key != "render":
                ck.no_unknown(block, DEFAULTS[key], key)
            d[key].update(block)
    for key in ("model", "sides", "hand_scale", "recycle_every"):
        if key in data:
            d[key] = data[key]
    out = {"format": CONFIG_FORMAT, "version": CONFIG_VERSION, "preset": preset}
    out["render"] = ck.render_settings(d["render"])
    if d["model"] is not None and not isinstance(d["model"], str):
        raise HandRigError(f"expected a model file path or null; got {d['model']!r}",
                           where="model")
    out["model"] = d["model"]
    sides = d["sides"]
    if not isinstance(sides, list) or not sides:
        raise HandRigError(f"expected a non-empty list of 'R'/'L'; got {sides!r}", where="sides")
    out["sides"] = [ck.side(s, f"sides[{i}]") for i, s in enumerate(sides)]
    out["hand_scale"] = ck.interval(d["hand_scale"], "hand_scale", 0.2, 5.0)
    p, w = d["posture"], "posture"
    pins = ck.interval(p["pins"], f"{w}.pins", 0, 25)
    if not all(float(v).is_integer() for v in pins):
        raise HandRigError(f"expected integer pin counts; got {p['pins']!r}", where=f"{w}.pins")
    for key in ("use_limits", "avoid_contact"):
        if not isinstance(p[key], bool):
            raise HandRigError(f"expected true or false; got {p[key]!r}", where=f"{w}.{key}")
    out["posture"] = {
        "grip": ck.interval(p["grip"], f"{w}.grip", -2.0, 2.0),
        "grip_flex_deg": ck.number(p["grip_flex_deg"], f"{w}.grip_flex_deg", -180, 180),
        "flex_sigma_deg": ck.number(p["flex_sigma_deg"], f"{w}.flex_sigma_deg", 0, 180),
        "abd_sigma_deg": ck.number(p["abd_sigma_deg"], f"{w}.abd_sigma_deg", 0, 180),
        "pins": [int(v) for v in pins],
        "strength": ck.number(p["strength"], f"{w}.strength", 0.0, 100.0),
        "use_limits": p["use_limits"],
        "avoid_contact": p["avoid_contact"],
    }
    c, w = d["camera"], "camera"
    origin = ck.choice(c["origin"], f"{w}.origin", CAMERA_ORIGINS)
    if origin != "hand" and c["distance_m"] is None:
        raise HandRigError(f"origin {origin!r} needs a distance range (framing the hand, "
                           "null, measures from the hand)", where=f"{w}.distance_m")
    out["camera"] = {
        "preset": c["preset"],
        "origin": origin,
        "azimuth_deg": ck.interval(c["azimuth_deg"], f"{w}.azimuth_deg", -360, 360),
        "elevation_deg": ck.interval(c["elevation_deg"], f"{w}.elevation_deg", -90, 90),
        "distance_m": (None if c["distance_m"] is None
                       else ck.interval(c["distance_m"], f"{w}.distance_m", 1e-3, 1e4)),
        "lens_mm": ck.interval(c["lens_mm"], f"{w}.lens_mm", 1.0, 5000.0),
        "sensor_mm": ck.number(c["sensor_mm"], f"{w}.sensor_mm", 1.0, 500.0),
        "roll_deg": ck.interval(c["roll_deg"], f"{w}.roll_deg", -180, 180),
        "target_jitter_m": ck.number(c["target_jitter_m"], f"{w}.target_jitter_m", 0.0, 10.0),
    }
    li, w = d["light"], "light"
    out["light"] = {
        "azimuth_offset_deg": ck.interval(li["azimuth_offset_deg"], f"{w}.azimuth_offset_deg",
                                          -360, 360),
        "elevation_deg": ck.interval(li["elevation_deg"], f"{w}.elevation_deg", -90, 90),
        "strength": ck.interval(li["strength"], f"{w}.strength", 0.0, 1000.0),
        "ambient": ck.interval(li["ambient"], f"{w}.ambient", 0.0, 100.0),
    }
    li, w = d["lighting"], "lighting"
    out["lighting"] = {"hdri": _folders(li["hdri"], f"{w}.hdri", BUNDLED),
                       "strength": ck.interval(li["strength"], f"{w}.strength", 0.0, 1000.0),
                       "rotation_deg": ck.interval(li["rotation_deg"], f"{w}.rotation_deg",
                                                   -360, 360),
                       "pitch_deg": ck.interval(li["pitch_deg"], f"{w}.pitch_deg", -90, 90),
                       "exposure_ev": ck.interval(li["exposure_ev"], f"{w}.exposure_ev",
                                                  -10, 10)}
    out["skin"] = _skin(d["skin"])
    b, w = d["background"], "background"
    lo, hi = ck.rgb(b["min"], f"{w}.min"), ck.rgb(b["max"], f"{w}.max")
    for i in range(3):
        if lo[i] > hi[i]:
            raise HandRigError(f"min {lo[i]:g} is above max {hi[i]:g}", where=f"{w}.min[{i}]")
    kind = ck.choice(b["kind"], f"{w}.kind", BACKGROUND_KINDS)
    photos = b["photos"]
    if photos is not None and (not isinstance(photos, str) or not photos):
        raise HandRigError(f"expected a folder of photos or null; got {photos!r}",
                           where=f"{w}.photos")
    if kind == "photos" and photos is None:
        raise HandRigError("kind 'photos' needs a folder in background.photos",
                           where=f"{w}.photos")
    if kind == "environment" and not out["lighting"]["hdri"]:
        raise HandRigError("kind 'environment' needs an HDR environment (lighting.hdri is "
                           "empty); use 'color' or 'photos'", where=f"{w}.kind")
    out["background"] = {"kind": kind, "photos": photos,
                         "photo_zoom": ck.interval(b["photo_zoom"], f"{w}.photo_zoom", 1.0, 10.0),
                         "min": lo, "max": hi}
    di, w = d["distractors"], "distractors"
    count = ck.interval(di["count"], f"{w}.count", 0, 64)
    if not all(float(v).is_integer() for v in count):
        raise HandRigError(f"expected integer counts; got {di['count']!r}", where=f"{w}.count")
    out["distractors"] = {"count": [int(v) for v in count],
                          "size_m": ck.interval(di["size_m"], f"{w}.size_m", 1e-3, 10.0),
                          "distance_m": ck.interval(di["distance_m"], f"{w}.distance_m",
                                                    0.0, 100.0)}
    out["recycle_every"] = ck.number(d["recycle_every"], "recycle_every", 0, 10**9,
                                     integer=True)
    return out


def _folders(v, where, bundled):
    """A list of folder paths (strings); ``bundled`` may stand for Blender's own files."""
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not all(isinstance(f, str) and f for f in v):
        raise HandRigError(f"expected a list of folders (or {bundled!r}); got {v!r}",
                           where=where)
    return list(v)


def _skin(s, w="skin"):
    """The normalised ``skin`` block."""
    for key in ("tones", "nail_tones"):
        if not isinstance(s[key], list) or not s[key]:
            raise HandRigError(f"expected a non-empty list of [r, g, b]; got {s[key]!r}",
                               where=f"{w}.{key}")
    out = {"shader": ck.choice(s["shader"], f"{w}.shader", SHADERS),
           "tones": [ck.rgb(t, f"{w}.tones[{i}]") for i, t in enumerate(s["tones"])],
           "jitter": ck.number(s["jitter"], f"{w}.jitter", 0.0, 1.0),
           "nail_tones": [ck.rgb(t, f"{w}.nail_tones[{i}]")
                          for i, t in enumerate(s["nail_tones"])],
           "nail_jitter": ck.number(s["nail_jitter"], f"{w}.nail_jitter", 0.0, 1.0)}
    for key, lo, hi in (("palm_lightness", 0.0, 1.0), ("detail", 0.0, 10.0),
                        ("crease_depth", 0.0, 1.0), ("roughness", 0.0, 1.0),
                        ("subsurface_mm", 0.0, 50.0)):
        out[key] = ck.interval(s[key], f"{w}.{key}", lo, hi)
    return out


def config_hash(config, model_dict=None, skeletons=None):
    """SHA-256 (first 16 hex digits) of the canonical JSON of a normalised config.

    Parameters
    ----------
    config : dict
        From :func:`parse_config`.
    model_dict : dict, optional
        The posture model actually used (so that editing the model file changes the
        hash even when its path does not).
    skeletons : dict, optional
        Side -> skeleton dict of the hands actually used.

    Returns
    -------
    str
    """
    # recycle_every is operational: it does not change any sample.
    doc = {"config": {k: v for k, v in config.items() if k != "recycle_every"},
           "model": model_dict}
    if skeletons:
        doc["skeletons"] = skeletons
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
