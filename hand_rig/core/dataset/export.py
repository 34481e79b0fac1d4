"""Exporters: FreiHAND-style arrays and COCO keypoints, from hand_rig annotations.

hand_rig keeps the 21 keypoints in the SPEC §5 order (wrist; thumb, index, middle,
ring, little, each base to tip) everywhere; that is also FreiHAND's and
COCO-WholeBody's hand order, so those exports copy it as is. Other orders are made
only here, at export (``order="rhd"``: RHD stores each finger tip to base).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import HandRigError
from ..jsonio import read_json, write_json
from ..skeleton import KEYPOINT_NAMES
from . import layout

#: Index lists into the SPEC §5 order for each export order.
ORDERS = {
    "hand_rig": list(range(21)),
    "rhd": [0] + [1 + 4 * f + (3 - j) for f in range(5) for j in range(4)],
}

#: Bones of the hand (pairs of SPEC §5 keypoint indices) for COCO's ``skeleton``.
EDGES = [(0, 1 + 4 * f) for f in range(5)] + [(1 + 4 * f + j, 2 + 4 * f + j)
                                              for f in range(5) for j in range(3)]


def _order(order):
    if order not in ORDERS:
        raise HandRigError(f"unknown keypoint order {order!r}; expected one of "
                           f"{', '.join(ORDERS)}", where="order")
    return ORDERS[order]


def iter_annotations(dataset_dir, limit=None):
    """Finished annotations of a dataset directory, by sample index.

    Parameters
    ----------
    dataset_dir : str or os.PathLike
    limit : int, optional
        Read only the first ``limit`` (by index); all by default.

    Returns
    -------
    list of (int, dict)
    """
    d = Path(dataset_dir)
    if not (d / layout.INFO).is_file():
        raise HandRigError(f"not a hand_rig dataset directory (no {layout.INFO})", where=str(d))
    done = layout.read_manifest(d, verify=False)
    indices = sorted(done)[:limit]
    return [(i, read_json(d / done[i]["files"]["annotation"])) for i in indices]


def freihand(annotations, out_dir, order="hand_rig"):
    """Write FreiHAND-style ``K``, ``xyz``, ``uv``, ``visible`` and ``images`` JSON files.

    ``xyz`` are camera coordinates in metres (OpenCV axes), ``uv = K @ xyz / z``.

    Parameters
    ----------
    annotations : list of (int, dict)
        From :func:`iter_annotations`.
    out_dir : str or os.PathLike
    order : str
        Keypoint order (see :data:`ORDERS`).

    Returns
    -------
    int
        Number of samples exported.
    """
    idx = _order(order)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ks, xyz, uv, vis, names = [], [], [], [], []
    for _, a in annotations:
        ks.append(a["camera"]["K"])
        xyz.append([a["keypoints_camera_m"][i] for i in idx])
        uv.append([a["keypoints_px"][i] for i in idx])
        v = a.get("visible")
        vis.append(None if v is None else [v[i] for i in idx])
        names.append(a.get("files", {}).get("image"))
    write_json(out / "K.json", ks, indent=None)
    write_json(out / "xyz.json", xyz, indent=None)
    write_json(out / "uv.json", uv, indent=None)
    write_json(out / "visible.json", vis, indent=None)
    write_json(out / "images.json", {"keypoint_order": [KEYPOINT_NAMES[i] for i in idx],
                                     "images": names})
    return len(ks)


def coco(annotations, out_path, order="hand_rig"):
    """Write one COCO keypoints JSON (category ``hand``, 21 keypoints).

    Keypoint flags: 2 visible, 1 in the image but occluded (depth test), 0 outside the
    image (its coordinates are then 0, as COCO wants). Without a render (no
    visibility) every keypoint inside the image is 2.

    Parameters
    ----------
    annotations : list of (int, dict)
    out_path : str or os.PathLike
    order : str

    Returns
    -------
    int
        Number of annotations written.
    """
    idx = _order(order)
    pos = {k: n for n, k in enumerate(idx)}
    images, anns = [], []
    for n, (i, a) in enumerate(annotations):
        w, h = a["camera"]["resolution"]
        images.append({"id": i, "file_name": a.get("files", {}).get("image"), "width": w,
                       "height": h})
        kps, xs, ys = [], [], []
        vis = a.get("visible")
        for k in idx:
            u, v = a["keypoints_px"][k]
            if not a["in_image"][k] or u is None:
                kps += [0.0, 0.0, 0]
                continue
            flag = 2 if vis is None or vis[k] else 1
            kps += [round(u, 2), round(v, 2), flag]
            xs.append(u)
            ys.append(v)
        bbox = ([min(xs), min(ys), max(xs) - min(xs), max(ys) - min(ys)] if xs
                else [0.0, 0.0, 0.0, 0.0])
        anns.append({"id": n + 1, "image_id": i, "category_id": 1, "iscrowd": 0,
                     "keypoints": kps, "num_keypoints": int(np.sum(np.array(kps[2::3]) > 0)),
                     "bbox": [round(b, 2) for b in bbox],
                     "area": round(bbox[2] * bbox[3], 2), "side": a.get("side")})
    doc = {"info": {"description": "hand_rig synthetic hands", "keypoint_order": order},
           "images": images, "annotations": anns,
           "categories": [{"id": 1, "name": "hand", "supercategory": "person",
                           "keypoints": [KEYPOINT_NAMES[k] for k in idx],
                           "skeleton": [[pos[a] + 1, pos[b] + 1] for a, b in EDGES]}]}
    write_json(out_path, doc, indent=None)
    return len(anns)


__all__ = ["ORDERS", "coco", "freihand", "iter_annotations"]
