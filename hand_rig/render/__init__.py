"""Headless rendering with the bpy module: posture sequences, datasets and the demo.

* :mod:`.scene` — the render scene, built once per process (hands, skin, material,
  lights, camera), posed per frame through the posture solver; image, depth and
  segmentation-mask passes; keypoint visibility from the posed skin (or the depth
  pass when other objects may occlude the hand).
* :mod:`.sequence` — ``python -m hand_rig render SEQUENCE.json``.
* :mod:`.dataset` — the Blender renderer of ``python -m hand_rig dataset``.
* :mod:`.demo` — the paper's experiment rendered headless (frames, contact sheet,
  video).
* :mod:`.ray_backend` — the optional Ray backend of ``dataset --ray``.
* :mod:`.preview` — ``dataset --export preview``: a contact sheet of samples with their
  keypoints and masks drawn.
* :mod:`.png` — PNG files to and from numpy through Blender's image API.

Everything numeric (sampling, cameras, annotations, manifest) is in
:mod:`hand_rig.core.dataset`; this package only talks to Blender.
"""
