"""Pictures of the skin pipeline for the docs (matplotlib; CLI only, not the add-on)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.skeleton import LINK_NAMES


def _light(vertices, faces, colors, light=(0.3, -0.4, 0.85)):
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    lv = np.asarray(light, float) / np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(n @ lv, 0.0, 1.0)
    out = colors.copy()
    out[:, :3] *= shade[:, None]
    return out


def _axes3d(fig, pos, pts, elev, azim):
    ax = fig.add_subplot(pos, projection="3d")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()
    return ax


def render_figures(out_dir, palmar, dorsal, result, pose_deg, weights=None,
                   weights_label="rigid link surfaces, shared edge lines"):
    """Write the five pictures of docs/skin.md.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Folder for the PNG files.
    palmar, dorsal : Scan
        The raw scans.
    result : SkinResult
        The pipeline's output.
    pose_deg : numpy.ndarray
        ``(25,)`` joint angles of the deformed picture.
    weights : tuple, optional
        Skin weights for the deformed picture (default rigid).
    weights_label : str
        What the weights are, for the deformed picture's title.

    Returns
    -------
    list of str
        Files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from ..core.jsonio import write_atomic
    from ..core.skin.quality import deform

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        import io

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        write_atomic(out / name, buf.getvalue())
        written.append(str(out / name))

    # 1. Raw range images (height above the platform).
    fig, axs = plt.subplots(1, 2, figsize=(10, 5))
    for ax, sc, title in ((axs[0], palmar, "palmar scan"), (axs[1], dorsal, "dorsal scan")):
        z = sc.points[..., 2] * 1e3
        im = ax.imshow(z, origin="lower", cmap="viridis")
        ax.set_title(f"{title} ({z.shape[0]} x {z.shape[1]}, height mm)")
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(im, ax=ax, shrink=0.7)
    save(fig, "skin_scans.png")

    # 2. Registered cloud.
    cloud, src = result.cloud, result.source
    sub = np.arange(0, len(cloud), max(1, len(cloud) // 40000))
    fig = plt.figure(figsize=(9, 7))
    ax = _axes3d(fig, 111, cloud, 20, -70)
    for s, col, lab in ((0, "tab:blue", "palmar"), (1, "tab:orange", "dorsal (registered)")):
        m = sub[src[sub] == s]
        ax.scatter(*cloud[m].T, s=0.3, c=col, label=lab, depthshade=False)
    ax.legend(loc="upper left", markerscale=12)
    ax.set_title("registered range data of the whole hand (paper Fig. 9)")
    save(fig, "skin_cloud.png")

    mesh = result.mesh
    v, f = mesh.vertices, mesh.faces
    cmap = plt.get_cmap("tab20")
    face_label = mesh.labels[f[:, 0]]
    colors = np.array([cmap(i % 20) for i in face_label], float)

    # 3. Wireframe (Fig. 12).
    fig = plt.figure(figsize=(9, 9))
    ax = _axes3d(fig, 111, v, 90, -90)
    ax.add_collection3d(Poly3DCollection(v[f], facecolors=(1, 1, 1, 0), edgecolors="k",
                                         linewidths=0.25))
    ax.set_title(f"wire-framed model (paper Fig. 12): {mesh.info['sections']} sections, "
                 f"ring {mesh.info['ring']}, {len(f)} triangles")
    save(fig, "skin_wireframe.png")

    # 4. Shaded surface (Fig. 15), coloured by link.
    fig = plt.figure(figsize=(12, 6))
    for pos, elev, azim, title in ((121, 90, -90, "palmar side"), (122, -90, -90, "dorsal side")):
        ax = _axes3d(fig, pos, v, elev, azim)
        light = (0.3, -0.4, 0.85) if elev > 0 else (0.3, -0.4, -0.85)
        ax.add_collection3d(Poly3DCollection(v[f], facecolors=_light(v, f, colors, light),
                                             edgecolors="none"))
        ax.set_title(title)
    fig.suptitle("polygon surface, one colour per link (paper Fig. 15)")
    save(fig, "skin_shaded.png")

    # 5. Deformed (Fig. 13).
    moved = deform(mesh, result.skeleton, pose_deg, weights)
    fig = plt.figure(figsize=(12, 6))
    for pos, elev, azim in ((121, 25, -60), (122, 0, 0)):
        ax = _axes3d(fig, pos, moved, elev, azim)
        ax.add_collection3d(Poly3DCollection(moved[f], facecolors=_light(
            moved, f, colors, (0.4, -0.6, 0.7)), edgecolors="none"))
    fig.suptitle(f"deformation of the skin model (paper Fig. 13): {weights_label}")
    save(fig, "skin_deformed.png")
    return written


__all__ = ["render_figures", "LINK_NAMES"]
