"""``python -m synthesizer inspect``: pictures of the face model for people to look at.

* ``mesh_feature_points.png``: the wireframe mesh (pyvista, off-screen) with every MPEG-4
  feature point of `protocol.feature_points` marked and labelled;
* ``expressions_apex.png``: neutral and the apex of each of the six expressions side by
  side, rendered by the synthesizer's own renderer from one-hot distributions (the BN and
  Eq. 11 give the FAPs, exactly as for a received frame);
* ``pose.png``: a few head poses, to see the eyes and mouth turn with the head.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from protocol.vocabulary import EXPRESSIONS

from .pipeline import FaceAnimator, FrameRenderer


def _label(image: np.ndarray, text: str) -> np.ndarray:
    out = image.copy()
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def expression_strip(renderer: FrameRenderer) -> np.ndarray:
    """(h, 7w, 3) BGR: neutral, then each expression's apex."""
    tiles = [_label(renderer.render(np.full(6, 1 / 6)), "neutral")]
    for i, name in enumerate(EXPRESSIONS):
        p = np.zeros(6)
        p[i] = 1.0
        tiles.append(_label(renderer.render(p), name))
    return np.hstack(tiles)


def pose_strip(renderer: FrameRenderer) -> np.ndarray:
    poses = [(0, 0, 0), (30, 0, 0), (-30, 0, 0), (0, 20, 0), (0, -20, 0), (0, 0, 20)]
    smile = np.array([0.5, 0.1, 0.1, 0.1, 0.1, 0.1])  # a mild smile: the eyes stay open
    return np.hstack([_label(renderer.render(smile, *p), f"yaw {p[0]} pitch {p[1]} roll {p[2]}") for p in poses])


def feature_point_picture(animator: FaceAnimator, path: Path, size: tuple[int, int] = (1000, 1100)) -> None:
    import pyvista

    pyvista.OFF_SCREEN = True
    face = animator.face
    skin = face.face_vertices
    tri = face.faces[(face.faces < skin.stop).all(axis=1)]
    mesh = pyvista.PolyData(face.vertices[:skin.stop], np.c_[np.full(len(tri), 3), tri].ravel())
    plotter = pyvista.Plotter(off_screen=True, window_size=size)
    plotter.set_background("white")
    plotter.add_mesh(mesh, color=(0.93, 0.80, 0.72), show_edges=True, edge_color=(0.55, 0.45, 0.42),
                     line_width=0.3, smooth_shading=True)
    for eye in face.eyes:
        ball = pyvista.Sphere(radius=eye.radius, center=eye.centre, theta_resolution=24, phi_resolution=24)
        plotter.add_mesh(ball, color=(0.95, 0.95, 0.95))
    names = sorted(face.feature_vertices)
    points = np.array([face.vertices[face.feature_vertices[n]] for n in names]) + [0, 0, 0.05]
    plotter.add_point_labels(points, names, point_size=9, font_size=11, point_color="red", text_color="black",
                             shape_opacity=0.6, always_visible=True)
    plotter.camera_position = [(0, -0.3, 45), (0, -0.3, 1), (0, 1, 0)]
    plotter.screenshot(str(path))
    plotter.close()


def write_pictures(out_dir: Path | str, width: int = 320, height: int = 240) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    animator = FaceAnimator()
    renderer = FrameRenderer(width, height, channel_order="bgr", animator=animator)
    try:
        paths = [out / "expressions_apex.png", out / "pose.png"]
        cv2.imwrite(str(paths[0]), expression_strip(renderer))
        cv2.imwrite(str(paths[1]), pose_strip(renderer))
    finally:
        renderer.close()
    mesh_path = out / "mesh_feature_points.png"
    feature_point_picture(animator, mesh_path)
    return [*paths, mesh_path]
