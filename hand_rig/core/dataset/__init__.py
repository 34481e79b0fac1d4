"""Scripted dataset generation and sequence rendering: the pure-numpy part.

* :mod:`.sequence` — the posture-sequence format (keys, interpolation, cameras).
* :mod:`.config` — dataset config (documented distributions) and its hash.
* :mod:`.sampler` — natural posture / camera / light / colour sampling per
  ``SeedSequence([seed, index])``.
* :mod:`.camera` — pinhole intrinsics ``K``, extrinsics, projection.
* :mod:`.layout` — shards, output layout, manifest and resume.
* :mod:`.runner` — the resumable, sharded generation loop.
* :mod:`.annotate`, :mod:`.export` — annotation documents, FreiHAND / COCO export.
* :mod:`.exr` — reads the uncompressed depth EXR Blender writes.

Nothing here imports bpy; the Blender side is :mod:`hand_rig.render`.
"""

from .camera import Camera, look_at
from .config import config_hash, load_config, parse_config
from .layout import parse_shard, read_manifest, shard_indices
from .runner import generate
from .sampler import Sampler, sample_rng
from .sequence import Sequence, load_sequence, parse_sequence

__all__ = ["Camera", "Sampler", "Sequence", "config_hash", "generate", "load_config",
           "load_sequence", "look_at", "parse_config", "parse_sequence", "parse_shard",
           "read_manifest", "sample_rng", "shard_indices"]
