"""Known scenes for tests: exact (noise-free) partial views of simple geometry by ray casting."""
from __future__ import annotations

import numpy as np
import open3d as o3d
import trimesh


def look_at_rays(eye: np.ndarray, target: np.ndarray, fov_deg: float = 30.0, pixels: int = 400) -> np.ndarray:
    """``(pixels², 6)`` pin-hole rays from ``eye`` towards ``target`` (square image)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    s = np.tan(np.radians(fov_deg) / 2) * np.linspace(-1, 1, pixels)
    a, b = np.meshgrid(s, s)
    d = z + a[..., None] * x + b[..., None] * y
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.concatenate([np.broadcast_to(eye, d.shape), d], axis=-1).reshape(-1, 6)


def observe(meshes: list[trimesh.Trimesh], eye, target, **kw) -> np.ndarray:
    """The points of ``meshes`` a noise-free pin-hole sensor at ``eye`` sees, ``(n, 3)``."""
    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(o3d.core.Tensor(m.vertices.astype(np.float32)), o3d.core.Tensor(m.faces.astype(np.uint32)))
    rays = look_at_rays(eye, target, **kw)
    t = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
    ok = np.isfinite(t)
    return rays[ok, :3] + t[ok, None] * rays[ok, 3:]


def box_on_table(size: float = 0.1, table: float = 0.6) -> list[trimesh.Trimesh]:
    """A cube of edge ``size`` standing on the table plane z = 0 (centred on the origin), and the table."""
    box = trimesh.creation.box(extents=[size] * 3)
    box.apply_translation([0, 0, size / 2])
    plane = trimesh.Trimesh(vertices=[[-table, -table, 0], [table, -table, 0], [table, table, 0], [-table, table, 0]],
                            faces=[[0, 1, 2], [0, 2, 3]])
    return [box, plane]


#: Where :func:`box_view`'s sensor stands: 0.6 m out, 0.5 m up, looking at the box from one side.
BOX_EYE = (0.6, 0.2, 0.5)


def box_view(size: float = 0.06, pixels: int = 240, eye=BOX_EYE) -> tuple[np.ndarray, np.ndarray]:
    """A cube of edge ``size`` on the table z = 0 seen from ``eye``: ``(points (n, 3), viewpoint (3,))``."""
    eye = np.asarray(eye, dtype=np.float64)
    return observe(box_on_table(size), eye, [0.0, 0.0, size / 2], pixels=pixels), eye
