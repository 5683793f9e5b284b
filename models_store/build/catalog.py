"""Procedural object catalog: watertight, metre-scale household-like objects.

Each category generator draws the object's largest bounding-box extent L from its category's
range, builds a closed, outward-wound solid around it from trimesh primitives (unions by the
``manifold`` engine), and so knows its [Bohg16] §V-B size set (bottles; small / medium / large
by L) from the draw. Sets are split per instance into train / validation / test.

Object frame: metres; origin at the centre of the bottom face of the axis-aligned bounding box
(z = 0 the lowest point), modelled in a natural resting pose. Why generated, the size rules and
the simplifications (idealised shapes, solid bottles, face budget): docs/methods/store.md
"Catalog".
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np
import trimesh
from trimesh.transformations import rotation_matrix, translation_matrix

from models_store.errors import InputError
from models_store.sets import SETS, SPLITS

SMALL_MAX_EXTENT = 0.12
"""Largest bounding-box extent (m) below which a non-bottle object is *small*.

About what one hand closes around (fruit, small cans, cups, small mugs and boxes)."""

MEDIUM_MAX_EXTENT = 0.22
"""Largest bounding-box extent (m) below which a non-bottle object is *medium*; at or above
it, *large* (tools with handles, large bowls and boxes, drills)."""

MAX_FACES = 6000
"""Face budget per procedural object: the ray caster and the labeller run on every face."""

CATEGORY_EXTENT_RANGES: dict[str, tuple[float, float]] = {
    "bottle": (0.18, 0.30),
    "can": (0.065, 0.17),
    "box": (0.05, 0.32),
    "mug": (0.10, 0.145),
    "bowl": (0.10, 0.28),
    "cup": (0.08, 0.16),
    "hammer": (0.25, 0.36),
    "spatula": (0.25, 0.35),
    "fruit": (0.06, 0.11),
    "banana": (0.15, 0.24),
    "drill": (0.18, 0.28),
    "jug": (0.16, 0.30),
    "pan": (0.18, 0.45),
}
"""Realistic range (m) of each category's largest bounding-box extent ``L``."""

CATEGORIES: tuple[str, ...] = tuple(CATEGORY_EXTENT_RANGES)

_SET_EXTENT_RANGES: dict[str, tuple[float, float]] = {
    "small": (0.0, SMALL_MAX_EXTENT),
    "medium": (SMALL_MAX_EXTENT, MEDIUM_MAX_EXTENT),
    "large": (MEDIUM_MAX_EXTENT, np.inf),
}
# A forced size draw keeps this far (m) from a set boundary so rounding cannot flip the set.
_SET_MARGIN = 0.002
_MIN_SET_SIZE_FOR_SPLITS = 3
_MAX_ATTEMPTS = 5
_SECTIONS = 48
_FOOT_BEVEL = 0.002  # m, chamfer where the side wall of a vessel meets the table


@dataclass(frozen=True)
class CatalogObject:
    """One catalog object.

    Attributes
    ----------
    object_id : str
        ``"<category>-<4 digits>"``, unique in the catalog, e.g. ``"mug-0003"``.
    category : str
        Category name (one of :data:`CATEGORIES` for procedural objects).
    object_set : str
        One of :data:`SETS`.
    split : str
        One of :data:`SPLITS`.
    mesh : trimesh.Trimesh
        Watertight, metres, object frame (module docstring).
    params : dict
        Generator (or import) parameters, JSON-serialisable; lengths in metres.
    source : str
        ``"procedural"`` or ``"import:<file name>"``.
    """

    object_id: str
    category: str
    object_set: str
    split: str
    mesh: trimesh.Trimesh
    params: dict
    source: str


# ---------------------------------------------------------------------------------------------
# mesh helpers


def _revolve(profile: Sequence[Sequence[float]], sections: int = _SECTIONS) -> trimesh.Trimesh:
    """Solid of revolution about +z of a closed ``(r, z)`` profile that starts and ends on the
    axis (``r = 0``); winding made outward."""
    mesh = trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=sections)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _along_x(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Rotate a mesh built along +z so that its axis lies along +x."""
    return mesh.apply_transform(rotation_matrix(np.pi / 2, [0.0, 1.0, 0.0]))


def _along_y(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Rotate a mesh built along +z so that its axis lies along +y."""
    return mesh.apply_transform(rotation_matrix(-np.pi / 2, [1.0, 0.0, 0.0]))


def _union(meshes: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.boolean.union(list(meshes), engine="manifold")


def _box(lo: Sequence[float], hi: Sequence[float]) -> trimesh.Trimesh:
    """Axis-aligned box spanning ``lo`` to ``hi`` (m)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return trimesh.creation.box(extents=hi - lo, transform=translation_matrix((lo + hi) / 2))


def _arc(centre: Sequence[float], radius: float, a0: float, a1: float, n: int) -> np.ndarray:
    """``n`` points ``(r, z)`` on a circular arc from angle ``a0`` to ``a1`` (radians)."""
    a = np.linspace(a0, a1, n)
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def to_object_frame(mesh: trimesh.Trimesh) -> np.ndarray:
    """Move a mesh into the object frame: the centre of its bounding box's bottom face to 0.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Any mesh; translated in place so that ``bounds[0, 2] == 0`` and its bounding box is
        centred in x and y.

    Returns
    -------
    (3,) float
        The translation applied (m), to carry points given in the mesh's previous frame along.
    """
    lo, hi = mesh.bounds
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    mesh.apply_translation(shift)
    return shift


def solid_problem(mesh: trimesh.Trimesh) -> str | None:
    """Why a mesh is not a valid catalog solid, or ``None`` when it is.

    A valid solid is watertight, winding-consistent and has a positive volume (outward
    normals); the grasp labeller's centre of mass and the ray caster's inside tests need all
    three.
    """
    if len(mesh.faces) < 4:
        return f"only {len(mesh.faces)} faces"
    if not mesh.is_watertight:
        return "not watertight"
    if not mesh.is_winding_consistent:
        return "winding is not consistent"
    if not mesh.volume > 0:
        return f"non-positive volume {mesh.volume:.3g} m^3"
    return None


def _params(**values) -> dict:
    """Generator parameters as JSON-serialisable Python floats / strings."""
    return {k: v if isinstance(v, str) else float(v) for k, v in values.items()}


# ---------------------------------------------------------------------------------------------
# category generators: each takes the largest extent L (m) and returns (mesh, params)


def _bottle(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Standing bottle: straight body, cosine shoulder, neck and a slightly wider cap.

    Height is the largest extent (``L`` in 0.18–0.30 m, diameter 0.05–0.09 m).
    """
    h = L
    R = rng.uniform(0.025, 0.045)
    r_neck = R * rng.uniform(0.28, 0.42)
    cap_h = rng.uniform(0.015, 0.025)
    z_shoulder = h * rng.uniform(0.55, 0.7)
    shoulder_h = min((R - r_neck) * rng.uniform(1.0, 1.8), 0.8 * (h - cap_h - z_shoulder))
    bevel = 0.004
    u = np.linspace(0.0, 1.0, 10)
    shoulder = np.column_stack(
        [r_neck + (R - r_neck) * (1 + np.cos(np.pi * u)) / 2, z_shoulder + shoulder_h * u]
    )
    r_cap = r_neck + 0.002
    profile = np.vstack(
        [
            [[0.0, 0.0], [R - bevel, 0.0]],
            _arc((R - bevel, bevel), bevel, -np.pi / 2, 0.0, 5)[1:],
            shoulder,
            [[r_neck, h - cap_h], [r_cap, h - cap_h], [r_cap, h - 0.002], [r_cap - 0.002, h]],
            [[0.0, h]],
        ]
    )
    return _revolve(profile), _params(
        height=h, diameter=2 * R, neck_diameter=2 * r_neck, shoulder_z=z_shoulder,
        shoulder_height=shoulder_h, cap_height=cap_h,
    )


def _can(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Beverage or food can: cylinder with a necked top rim, recessed lid and domed bottom.

    Tall cans have their height as ``L`` (diameter 0.053–0.10 m); short wide (tuna-style) cans,
    drawn with probability 0.25 when ``L`` <= 0.10 m, have their diameter as ``L``.
    """
    if L <= 0.10 and rng.uniform() < 0.25:
        d, h = L, rng.uniform(0.035, 0.9 * L)
    else:
        d, h = rng.uniform(0.053, min(0.10, L)), L
    R = d / 2
    neck = rng.uniform(0.003, 0.006)
    profile = [
        [0.0, 0.004], [0.8 * R, 0.001], [R - 0.003, 0.0], [R, 0.004],
        [R, h - 0.012], [R - neck, h - 0.003], [R - neck + 0.001, h], [R - neck - 0.002, h],
        [R - neck - 0.003, h - 0.004], [0.0, h - 0.004],
    ]
    return _revolve(profile), _params(height=h, diameter=d, neck_inset=neck)


def _box_object(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Cuboid packaging box: longest side ``L``, the other two 0.03–0.08 m — the elongated
    packages a parallel-jaw hand meets (toothpaste, tea, pasta, foil boxes). A box resting on its
    largest face must be spanned across a side it shows from above, so a carton with two sides
    wider than the aperture could never be taken and would only add negatives."""
    sides = np.array([L, *np.minimum(rng.uniform(0.03, 0.08, 2), L)])
    sides = rng.permutation(sides)
    return _box(-sides / 2, sides / 2), _params(size_x=sides[0], size_y=sides[1], size_z=sides[2])


def _vessel_outside(r_bottom: float, r_top: float, h: float) -> np.ndarray:
    """``(r, z)`` outside of a straight, tapered vessel wall: from the axis at z = 0 along the
    bottom, a 2 mm foot bevel, up to ``r_top`` at ``h``."""
    slope = (r_top - r_bottom) / h
    return np.array(
        [[0.0, 0.0], [r_bottom - _FOOT_BEVEL, 0.0], [r_bottom + slope * _FOOT_BEVEL, _FOOT_BEVEL], [r_top, h]]
    )


def _open_vessel_profile(r_bottom: float, r_top: float, h: float, wall: float, base: float) -> np.ndarray:
    """Closed ``(r, z)`` profile of a straight-walled open vessel (cup, glass).

    :func:`_vessel_outside` (up to the rim), a round rim of diameter ``wall`` topping at ``h``,
    and an inner wall offset horizontally by ``wall`` down to a flat inner bottom at z = ``base``.
    """
    r_base = r_bottom + (r_top - r_bottom) * base / h
    h_wall = h - wall / 2  # the rim's round top reaches h
    r_rim = r_bottom + (r_top - r_bottom) * h_wall / h
    return np.vstack(
        [
            _vessel_outside(r_bottom, r_top, h)[:-1],
            _arc((r_rim - wall / 2, h_wall), wall / 2, 0.0, np.pi, 9),
            [[r_base - wall, base], [0.0, base]],
        ]
    )


def _cup(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Tapered drinking cup / glass, open top, wall 2.5–4 mm, thick base.

    Height is ``L`` (0.08–0.16 m); top diameter 0.06–0.095 m (at most 0.95 L); bottom diameter
    0.65–0.85 of the top.
    """
    h = L
    d_top = rng.uniform(0.06, min(0.095, 0.95 * L))
    d_bottom = d_top * rng.uniform(0.65, 0.85)
    wall = rng.uniform(0.0025, 0.004)
    base = rng.uniform(0.005, 0.015)
    profile = _open_vessel_profile(d_bottom / 2, d_top / 2, h, wall, base)
    return _revolve(profile), _params(
        height=h, top_diameter=d_top, bottom_diameter=d_bottom, wall=wall, base=base
    )


def _loop_handled_vessel(R: float, r_bottom: float, h: float, wall: float, base: float, a: float, b: float,
                         k: float, stretch: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Open, slightly tapered vessel with a D-shaped loop handle on its +x side (mug, jug).

    The handle is a torus in the xz plane, stretched vertically by ``stretch``, centred ``k · a``
    outside the wall at mid-height, so that its outer arc forms the handle and leaves a
    through-hole: (solid body ∪ torus) minus the cavity (manifold booleans), which also removes
    the part of the torus that would poke into the vessel.

    Returns
    -------
    mesh : trimesh.Trimesh
        Object frame (:func:`to_object_frame` applied).
    hole : (3,) float
        Centre of the handle's through-hole, object frame, metres.
    """
    body = _revolve(np.vstack([_vessel_outside(r_bottom, R, h), [[0.0, h]]]))
    z_c = h / 2
    x_c = R + k * a
    handle = trimesh.creation.torus(a, b, major_sections=40, minor_sections=12)
    handle.apply_transform(np.diag([1.0, stretch, 1.0, 1.0]))
    handle.apply_transform(rotation_matrix(np.pi / 2, [1.0, 0.0, 0.0]))  # its y becomes z
    handle.apply_translation([x_c, 0.0, z_c])
    # the cavity pokes out above the rim so that no face of it coincides with the body's
    slope = (R - r_bottom) / h
    cavity = _revolve(
        [[0.0, base], [r_bottom + slope * base - wall, base],
         [R + slope * 0.02 - wall, h + 0.02], [0.0, h + 0.02]]
    )
    mesh = trimesh.boolean.difference([_union([body, handle]), cavity], engine="manifold")
    hole = np.array([x_c, 0.0, z_c]) + to_object_frame(mesh)
    return mesh, hole


def _mug(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Mug: open, slightly tapered body (wall 3–5 mm, flat rim) with a D-shaped handle
    (:func:`_loop_handled_vessel`). The width (body diameter + handle reach, along +x) is ``L``
    (0.10–0.145 m).
    """
    a = L * rng.uniform(0.17, 0.22)  # torus major radius
    b = L * rng.uniform(0.045, 0.06)  # torus tube radius
    k = rng.uniform(0.15, 0.4)  # torus centre outside the wall, in units of a
    R = (L - a * (1 + k) - b) / 2
    h = float(np.clip(2 * R * rng.uniform(0.9, 1.3), 2 * (a + b + 0.008), 0.98 * L))
    stretch = min(rng.uniform(1.0, 1.35), (h / 2 - 0.008) / (a + b))  # handle height / width
    wall = rng.uniform(0.003, 0.005)
    base = rng.uniform(0.005, 0.008)
    r_bottom = R * rng.uniform(0.9, 1.0)
    mesh, hole = _loop_handled_vessel(R, r_bottom, h, wall, base, a, b, k, stretch)
    return mesh, _params(
        width=L, height=h, diameter=2 * R, bottom_diameter=2 * r_bottom, wall=wall, base=base,
        handle_major_radius=a, handle_minor_radius=b, handle_stretch=stretch,
        handle_hole_x=hole[0], handle_hole_y=hole[1], handle_hole_z=hole[2],
    )


def _jug(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Jug / pitcher: a tall open vessel (wall 3–5 mm) with a tall loop handle a hand closes around.

    The height is ``L`` (0.16–0.30 m); body diameter 0.08–0.13 m (at most 0.75 L); the handle
    (:func:`_loop_handled_vessel`) has an 18–26 mm thick tube and spans about half the height,
    the part of a jug a parallel jaw takes (the body is wider than the aperture).
    """
    h = L
    R = rng.uniform(0.04, min(0.065, 0.375 * L))
    b = rng.uniform(0.009, 0.013)
    a = rng.uniform(0.03, 0.042)
    k = rng.uniform(0.2, 0.45)
    stretch = min(rng.uniform(1.6, 2.2), (h / 2 - 0.012) / (a + b))
    wall = rng.uniform(0.003, 0.005)
    base = rng.uniform(0.006, 0.01)
    r_bottom = R * rng.uniform(0.85, 1.0)
    mesh, hole = _loop_handled_vessel(R, r_bottom, h, wall, base, a, b, k, stretch)
    return mesh, _params(
        height=h, diameter=2 * R, bottom_diameter=2 * r_bottom, wall=wall, base=base,
        handle_major_radius=a, handle_minor_radius=b, handle_stretch=stretch,
        handle_hole_x=hole[0], handle_hole_y=hole[1], handle_hole_z=hole[2],
    )


def _pan(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Pan (frying pan, saucepan, milk pan): a shallow open vessel with a long straight handle.

    The overall length (rim to handle end, along +x) is ``L`` (0.18–0.45 m): the handle is
    0.38–0.5 of it, a round bar 18–24 mm thick rising 3–12° from the rim, so it stands off the
    table where a parallel jaw closes around it from above or from the side. Body diameter is
    the rest, height 0.25–0.6 of the diameter (at least 35 mm), wall 2.5–4 mm.
    """
    handle_len = L * rng.uniform(0.38, 0.5)
    d = L - handle_len
    R = d / 2
    h = max(0.035, d * rng.uniform(0.25, 0.6))
    r_bottom = R * rng.uniform(0.8, 0.95)
    wall = rng.uniform(0.0025, 0.004)
    base = rng.uniform(0.004, 0.007)
    r_handle = rng.uniform(0.009, 0.012)
    tilt = np.deg2rad(rng.uniform(3.0, 12.0))
    body = _revolve(np.vstack([_vessel_outside(r_bottom, R, h), [[0.0, h]]]))
    # the bar starts inside the wall below the rim and runs out along +x, rising by ``tilt``
    start = np.array([R - 2 * wall, 0.0, h - r_handle - 0.004])
    reach = handle_len + 2 * wall  # the horizontal run from the start to the handle end
    bar_len = reach / np.cos(tilt)
    bar = trimesh.creation.cylinder(r_handle, bar_len, sections=20)
    bar.apply_translation([0.0, 0.0, bar_len / 2])
    bar.apply_transform(rotation_matrix(np.pi / 2 - tilt, [0.0, 1.0, 0.0]))  # +z to +x, then up by tilt
    bar.apply_translation(start)
    slope = (R - r_bottom) / h
    cavity = _revolve(
        [[0.0, base], [r_bottom + slope * base - wall, base], [R + slope * 0.02 - wall, h + 0.02], [0.0, h + 0.02]]
    )
    mesh = trimesh.boolean.difference([_union([body, bar]), cavity], engine="manifold")
    return mesh, _params(
        length=L, diameter=d, height=h, bottom_diameter=2 * r_bottom, wall=wall, base=base,
        handle_length=handle_len, handle_radius=r_handle, handle_tilt_deg=np.rad2deg(tilt),
    )


def _bowl(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Bowl: elliptical-quarter shell on a flat foot, open top, round rim.

    Rim diameter is ``L`` (0.10–0.28 m), height 0.28–0.45 L, wall ~2.5 % of L (3–8 mm).
    The inner surface shrinks both semi-axes of the outer quarter-ellipse by the wall, so the
    shell is ``wall`` thick at the rim and ``base`` thick at the bottom.
    """
    R = L / 2
    h = L * rng.uniform(0.28, 0.45)
    wall = float(np.clip(L * 0.025, 0.003, 0.008)) * rng.uniform(0.85, 1.15)
    base = wall * rng.uniform(1.0, 1.5)
    R_foot = R * rng.uniform(0.3, 0.5)
    h_wall = h - wall / 2  # the rim's round top reaches h
    theta = np.linspace(0.0, np.pi / 2, 14)
    outer = np.column_stack([R_foot + (R - R_foot) * np.sin(theta), h_wall * (1 - np.cos(theta))])
    inner = np.column_stack(
        [R_foot + (R - wall - R_foot) * np.sin(theta), base + (h_wall - base) * (1 - np.cos(theta))]
    )[::-1]
    profile = np.vstack(
        [[[0.0, 0.0]], outer, _arc((R - wall / 2, h_wall), wall / 2, 0.0, np.pi, 9)[1:-1], inner,
         [[0.0, base]]]
    )
    return _revolve(profile, sections=64), _params(
        rim_diameter=L, height=h, wall=wall, base=base, foot_diameter=2 * R_foot
    )


def _hammer(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Claw hammer lying flat: handle along +x, head along y (round face + wedge claw).

    Overall length (head face to handle end, along x) is ``L`` (0.25–0.36 m); head length
    0.09–0.13 m; handle swells from the neck to the grip and ends in a round cap.
    """
    head_len = rng.uniform(0.09, 0.13)
    r_face = rng.uniform(0.018, 0.024)
    face_len = head_len * rng.uniform(0.45, 0.55)
    r_neck = rng.uniform(0.009, 0.011)
    # a rubber-gripped handle 30–38 mm thick (a hand-filling grip, as on most claw hammers)
    r_grip = min(rng.uniform(0.015, 0.019), r_face - 0.002)  # the head stands proud of the grip
    handle_len = L - r_face  # from the head axis (x = 0) to the handle end
    cap = r_grip * 0.8  # elliptical end cap, semi-axes r_grip (radial) and cap (axial)
    z = np.linspace(0.0, handle_len - cap, 6)
    radius = r_neck + (r_grip - r_neck) * (z / z[-1]) ** 1.5
    a = np.linspace(0.0, np.pi / 2, 6)[1:]
    end = np.column_stack([r_grip * np.cos(a), handle_len - cap + cap * np.sin(a)])
    profile = np.vstack([[[0.0, 0.0]], np.column_stack([radius, z]), end])
    handle = _along_x(_revolve(profile, sections=24))
    face = _along_y(trimesh.creation.cylinder(r_face, face_len, sections=32))
    face.apply_translation([0.0, face_len / 2, 0.0])
    claw_len = head_len - face_len
    root = np.array([[sx * r_face, 0.0, sz * r_face] for sx in (-1, 1) for sz in (-1, 1)])
    tip = np.array([[sx * r_face * 0.8, -claw_len, sz * 0.002] for sx in (-1, 1) for sz in (-1, 1)])
    claw = trimesh.convex.convex_hull(np.vstack([root + [0.0, 0.001, 0.0], tip]))
    mesh = _union([handle, face, claw])
    return mesh, _params(
        length=L, head_length=head_len, face_radius=r_face, face_length=face_len,
        handle_neck_radius=r_neck, handle_grip_radius=r_grip,
    )


def _spatula(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Spatula lying flat: round handle along +x, thin neck, flat blade 3–5 mm thick.

    Overall length is ``L`` (0.25–0.35 m); blade 0.05–0.085 m wide with rounded far corners.
    """
    r_handle = rng.uniform(0.008, 0.012)
    handle_len = L * rng.uniform(0.45, 0.55)
    neck_len = L * rng.uniform(0.08, 0.14)
    blade_t = rng.uniform(0.003, 0.005)
    blade_w = rng.uniform(0.05, 0.085)
    neck_w = rng.uniform(0.012, 0.02)
    corner = blade_w * rng.uniform(0.1, 0.3)
    x0, x1 = handle_len + neck_len, L
    cap = r_handle
    z = np.linspace(cap, handle_len, 4)
    profile = np.vstack(
        [[[0.0, 0.0]], _arc((0.0, cap), r_handle, -np.pi / 2, 0.0, 6)[1:],
         np.column_stack([np.full(4, r_handle), z])[1:], [[0.0, handle_len]]]
    )
    handle = _along_x(_revolve(profile, sections=24))
    neck = _box([handle_len - 0.01, -neck_w / 2, -blade_t / 2], [x0 + 0.002, neck_w / 2, blade_t / 2])
    near = [[x0, sy * blade_w * 0.35] for sy in (-1, 1)]
    far = np.vstack(
        [_arc((x1 - corner, blade_w / 2 - corner), corner, 0.0, np.pi / 2, 5),
         _arc((x1 - corner, -blade_w / 2 + corner), corner, -np.pi / 2, 0.0, 5)]
    )
    outline = np.vstack([near, far])
    blade = trimesh.convex.convex_hull(
        np.vstack([np.column_stack([outline, np.full(len(outline), s * blade_t / 2)])
                   for s in (-1, 1)])
    )
    mesh = _union([handle, neck, blade])
    return mesh, _params(
        length=L, handle_length=handle_len, handle_radius=r_handle, neck_length=neck_len,
        blade_thickness=blade_t, blade_width=blade_w, blade_length=x1 - x0,
    )


def _fit_extent(mesh: trimesh.Trimesh, L: float) -> float:
    """Scale ``mesh`` in place about the origin so its largest extent is ``L``; the factor."""
    factor = L / float(np.max(mesh.extents))
    mesh.apply_scale(factor)
    return factor


def _fruit(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Apple/orange-like fruit: ellipsoid with low-frequency radial noise and stem dimples.

    An icosphere is displaced radially by ``r(u) = L/2 e(u) (1 + noise(u) - dimples(u))``:
    ``e`` the radius of an ellipsoid of semi-axes (1, 0.88–1, 0.8–1.05), ``noise`` three
    random plane waves of direction-space frequency <= 3 (amplitude <= 3 %), ``dimples``
    Gaussian dents at both poles. A positive radial function of the direction keeps the
    surface embedded and watertight. Largest extent
    ``L`` (0.06–0.11 m).
    """
    sphere = trimesh.creation.icosphere(subdivisions=3)
    u = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    radii = np.array([1.0, rng.uniform(0.88, 1.0), rng.uniform(0.8, 1.05)])
    ellipsoid = 1.0 / np.linalg.norm(u / radii, axis=1)
    waves = rng.normal(size=(3, 3))
    waves *= rng.uniform(1.0, 3.0, (3, 1)) / np.linalg.norm(waves, axis=1, keepdims=True)
    amplitude = rng.uniform(0.0, 0.01, 3)
    noise = (amplitude * np.cos(u @ waves.T + rng.uniform(0, 2 * np.pi, 3))).sum(axis=1)
    polar = np.arccos(np.clip(u[:, 2], -1.0, 1.0))
    top, bottom = rng.uniform(0.0, 0.15), rng.uniform(0.0, 0.08)
    dimples = top * np.exp(-(polar / 0.35) ** 2) + bottom * np.exp(-((np.pi - polar) / 0.3) ** 2)
    sphere.vertices = u * (L / 2 * ellipsoid * (1 + noise - dimples))[:, None]
    factor = _fit_extent(sphere, L)
    return sphere, _params(
        extent=L, radius_ratio_y=radii[1], radius_ratio_z=radii[2], top_dimple=top,
        bottom_dimple=bottom, noise_amplitude=amplitude.sum(), fit_scale=factor,
    )


def _banana(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Banana lying on its side: a tube along a planar arc, tapering to both tips.

    The centreline is a circular arc in the xy plane bent by 0.7–1.3 rad; the cross-section
    radius is ``rho_max sin(pi s)^0.5`` with a five-fold ridge of 4–8 %, closed by one vertex
    at each tip. Largest extent (the chord, along x) ``L`` (0.15–0.24 m).
    """
    bend = rng.uniform(0.7, 1.3)
    rho_max = L * rng.uniform(0.08, 0.1)
    ridge = rng.uniform(0.04, 0.08)
    n_s, n_phi = 40, 20
    s = np.linspace(0.0, 1.0, n_s + 1)[1:-1]
    R = L / (2 * np.sin(bend / 2))
    angle = (s - 0.5) * bend
    centre = np.column_stack([R * np.sin(angle), R * (1 - np.cos(angle)), np.zeros_like(s)])
    inward = np.column_stack([-np.sin(angle), np.cos(angle), np.zeros_like(s)])
    phi = np.linspace(0.0, 2 * np.pi, n_phi, endpoint=False)
    rho = rho_max * np.sin(np.pi * s)[:, None] ** 0.5 * (1 + ridge * np.cos(5 * phi))[None, :]
    ring = (np.cos(phi)[None, :, None] * inward[:, None, :]
            + np.sin(phi)[None, :, None] * np.array([0.0, 0.0, 1.0]))
    rings = centre[:, None, :] + rho[..., None] * ring
    tips = np.array([[-R * np.sin(bend / 2), R * (1 - np.cos(bend / 2)), 0.0],
                     [R * np.sin(bend / 2), R * (1 - np.cos(bend / 2)), 0.0]])
    vertices = np.vstack([rings.reshape(-1, 3), tips])
    idx = np.arange(len(s) * n_phi).reshape(len(s), n_phi)
    nxt = np.roll(idx, -1, axis=1)
    quads_a = np.stack([idx[:-1], idx[1:], nxt[1:]], axis=-1).reshape(-1, 3)
    quads_b = np.stack([idx[:-1], nxt[1:], nxt[:-1]], axis=-1).reshape(-1, 3)
    first, last = len(vertices) - 2, len(vertices) - 1
    cap0 = np.column_stack([np.full(n_phi, first), idx[0], nxt[0]])
    cap1 = np.column_stack([np.full(n_phi, last), nxt[-1], idx[-1]])
    mesh = trimesh.Trimesh(vertices, np.vstack([quads_a, quads_b, cap0, cap1]))
    if mesh.volume < 0:
        mesh.invert()
    factor = _fit_extent(mesh, L)
    return mesh, _params(
        extent=L, bend=bend, max_radius=rho_max, ridge=ridge, fit_scale=factor
    )


def _drill(rng: np.random.Generator, L: float) -> tuple[trimesh.Trimesh, dict]:
    """Pistol-grip cordless drill standing on its battery.

    Motor body (cylinder along +x) with a narrower chuck in front, a grip (box) tilted
    10–20° forward from the vertical, and a battery pack (box) on the table. The body length
    makes the overall length about ``L`` (0.18–0.28 m); the drill is then scaled onto ``L``
    exactly (``fit_scale``, about 0.85–1.03; the other params are before that scale).
    """
    r_chuck, chuck_len = rng.uniform(0.014, 0.019), rng.uniform(0.03, 0.045)
    r_body, body_len = rng.uniform(0.026, 0.034), float(np.clip(L - chuck_len, 0.12, 0.24))
    grip = np.array([rng.uniform(0.032, 0.04), rng.uniform(0.028, 0.034), rng.uniform(0.09, 0.12)])
    battery = np.array([rng.uniform(0.075, 0.1), rng.uniform(0.06, 0.075), rng.uniform(0.03, 0.045)])
    tilt = np.deg2rad(rng.uniform(10.0, 20.0))
    z_axis = battery[2] + grip[2] * np.cos(tilt) + 0.5 * r_body
    body = _along_x(trimesh.creation.cylinder(r_body, body_len, sections=32))
    body.apply_translation([0.0, 0.0, z_axis])
    chuck = _along_x(trimesh.creation.cylinder(r_chuck, chuck_len + 0.005, sections=24))
    chuck.apply_translation([body_len / 2 + chuck_len / 2 - 0.0025, 0.0, z_axis])
    handle = _box([-grip[0] / 2, -grip[1] / 2, 0.0], [grip[0] / 2, grip[1] / 2, grip[2] + 0.02])
    handle.apply_transform(rotation_matrix(tilt, [0.0, 1.0, 0.0]))
    x_grip = -body_len * 0.15
    handle.apply_translation([x_grip, 0.0, battery[2] - 0.005])
    pack = _box([x_grip - battery[0] / 2, -battery[1] / 2, 0.0],
                [x_grip + battery[0] / 2, battery[1] / 2, battery[2]])
    mesh = _union([body, chuck, handle, pack])
    factor = _fit_extent(mesh, L)
    return mesh, _params(
        extent=L, body_radius=r_body, body_length=body_len, chuck_radius=r_chuck,
        chuck_length=chuck_len, grip_tilt=tilt, battery_height=battery[2], fit_scale=factor,
    )


_GENERATORS: dict[str, Callable[[np.random.Generator, float], tuple[trimesh.Trimesh, dict]]] = {
    "bottle": _bottle,
    "can": _can,
    "box": _box_object,
    "mug": _mug,
    "bowl": _bowl,
    "cup": _cup,
    "hammer": _hammer,
    "spatula": _spatula,
    "fruit": _fruit,
    "banana": _banana,
    "drill": _drill,
    "jug": _jug,
    "pan": _pan,
}


# ---------------------------------------------------------------------------------------------
# public API


def object_set_for(category: str, mesh: trimesh.Trimesh) -> str:
    """The [Bohg16] §V-B set of an object.

    Parameters
    ----------
    category : str
        Category name; ``"bottle"`` always goes to ``"bottles"``.
    mesh : trimesh.Trimesh
        The object (metres).

    Returns
    -------
    str
        ``"bottles"``, or by the largest bounding-box extent ``L``: ``"small"`` if
        ``L < SMALL_MAX_EXTENT``, ``"medium"`` if ``L < MEDIUM_MAX_EXTENT``, else ``"large"``.
    """
    if category == "bottle":
        return "bottles"
    extent = float(np.max(mesh.extents))
    if extent < SMALL_MAX_EXTENT:
        return "small"
    return "medium" if extent < MEDIUM_MAX_EXTENT else "large"


def _extent_range(category: str, object_set: str | None) -> tuple[float, float] | None:
    """Range of ``L`` for a category, narrowed to a size set (``None`` if they do not meet)."""
    lo, hi = CATEGORY_EXTENT_RANGES[category]
    if object_set is None:
        return lo, hi
    if (object_set == "bottles") != (category == "bottle"):
        return None
    if object_set == "bottles":
        return lo, hi
    set_lo, set_hi = _SET_EXTENT_RANGES[object_set]
    lo, hi = max(lo, set_lo + _SET_MARGIN), min(hi, set_hi - _SET_MARGIN)
    return (lo, hi) if lo < hi else None


def generate_object(
    category: str, rng: np.random.Generator, *, object_set: str | None = None
) -> tuple[trimesh.Trimesh, dict]:
    """Generate one procedural object.

    Parameters
    ----------
    category : str
        One of :data:`CATEGORIES`.
    rng : numpy.random.Generator
        Source of every random draw (same state -> identical vertices).
    object_set : str, optional
        Restrict the largest-extent draw to one size set (``"small"``, ``"medium"``,
        ``"large"``; ``"bottles"`` for the bottle category). Default: the category's full range.

    Returns
    -------
    mesh : trimesh.Trimesh
        Watertight, winding-consistent, positive volume, <= :data:`MAX_FACES` faces, metres,
        object frame (z-min 0, bounding box centred in x, y).
    params : dict
        The generator's parameters (JSON-serialisable), including ``extent`` (m).

    Raises
    ------
    InputError
        Unknown category, or a size set the category cannot reach.
    RuntimeError
        No valid solid after several draws (a generator bug, not a user error).
    """
    if category not in _GENERATORS:
        raise InputError("category", f"unknown category {category!r}; known: {', '.join(CATEGORIES)}")
    extent_range = _extent_range(category, object_set)
    if extent_range is None:
        raise InputError("object_set", f"category {category!r} has no objects in set {object_set!r}")
    problem = None
    for _ in range(_MAX_ATTEMPTS):
        L = rng.uniform(*extent_range)
        mesh, params = _GENERATORS[category](rng, L)
        to_object_frame(mesh)
        problem = solid_problem(mesh)
        if problem is None and len(mesh.faces) > MAX_FACES:
            problem = f"{len(mesh.faces)} faces > {MAX_FACES}"
        if problem is None:
            params["extent"] = float(np.max(mesh.extents))
            params["extent_draw"] = object_set or "natural"
            return mesh, params
    raise RuntimeError(f"{category} generator gave no valid solid in {_MAX_ATTEMPTS} draws: {problem}")


def _plan(n_objects: int, categories: Sequence[str]) -> list[tuple[str, str | None]]:
    """Category and forced size set (or ``None``) of every object of a catalog.

    Up to three rounds first reserve one object per set (bottles, small, medium, large) from
    the least-used category able to reach it, so that every set gets the three objects a
    train / validation / test split needs; the remaining objects go round-robin to the
    least-used category with a natural (unforced) size draw. This biases the size draws of the
    reserved objects only. With the default categories and 16 objects, the 12 reserved ones
    cover 10 distinct categories.
    """
    counts = {c: 0 for c in categories}
    plan: list[tuple[str, str | None]] = []

    def take(candidates: Sequence[str], object_set: str | None) -> None:
        best = min(candidates, key=lambda c: (counts[c], categories.index(c)))
        counts[best] += 1
        plan.append((best, object_set))

    for _ in range(_MIN_SET_SIZE_FOR_SPLITS):
        for object_set in SETS:
            feasible = [c for c in categories if _extent_range(c, object_set) is not None]
            if feasible and len(plan) < n_objects:
                take(feasible, object_set)
    while len(plan) < n_objects:
        take(categories, None)
    order = sorted(range(n_objects), key=lambda i: (categories.index(plan[i][0]), i))
    return [plan[i] for i in order]


def make_catalog(
    n_objects: int, seed: int, categories: Sequence[str] = CATEGORIES
) -> list[CatalogObject]:
    """Generate a catalog of procedural objects, balanced over categories, with sets and splits.

    Parameters
    ----------
    n_objects : int
        Number of objects (>= 1).
    seed : int
        Seed; object ``i`` draws from ``default_rng([seed, i])``, so the same seed gives
        identical vertices.
    categories : sequence of str
        Categories to draw from (default all of :data:`CATEGORIES`).

    Returns
    -------
    list of CatalogObject
        Ordered by category, ids ``"<category>-<i:04d>"`` with ``i`` the position. With the
        default categories and ``n_objects >= 16``, every set holds >= 3 objects (so each has
        train, validation and test) and >= 6 categories appear (see :func:`_plan`).
    """
    if n_objects < 1:
        raise InputError("n_objects", f"must be >= 1, got {n_objects}")
    categories = list(dict.fromkeys(categories))
    unknown = [c for c in categories if c not in _GENERATORS]
    if not categories or unknown:
        raise InputError("categories", f"unknown or empty categories {unknown}; known: {', '.join(CATEGORIES)}")
    objects = []
    for i, (category, object_set) in enumerate(_plan(n_objects, categories)):
        mesh, params = generate_object(category, np.random.default_rng([seed, i]), object_set=object_set)
        objects.append(CatalogObject(
            object_id=f"{category}-{i:04d}", category=category,
            object_set=object_set_for(category, mesh), split=SPLITS[0], mesh=mesh,
            params=params, source="procedural",
        ))
    return split_instances(objects, seed)


def _split_counts(n: int, fractions: Sequence[float]) -> tuple[int, int, int]:
    """Train / validation / test counts of a set of ``n`` objects.

    With ``n >= 3`` each split gets at least one object; with two, one train and one test;
    with one, train only.
    """
    if n < _MIN_SET_SIZE_FOR_SPLITS:
        return (1, 0, 0) if n == 1 else (n - 1, 0, 1) if n == 2 else (0, 0, 0)
    n_val = max(1, int(round(fractions[1] * n)))
    n_test = max(1, int(round(fractions[2] * n)))
    while n - n_val - n_test < 1:
        if n_val >= n_test:
            n_val -= 1
        else:
            n_test -= 1
    return n - n_val - n_test, n_val, n_test


def split_instances(
    objects: Sequence[CatalogObject], seed: int, fractions: Sequence[float] = (0.6, 0.2, 0.2)
) -> list[CatalogObject]:
    """Split each set's objects by instance into train / validation / test ([Bohg16] §V-B).

    Parameters
    ----------
    objects : sequence of CatalogObject
        Objects with their ``object_set`` assigned; their current ``split`` is ignored.
    seed : int
        Seed of the per-set permutation (objects ordered by id first, so the result does not
        depend on the input order).
    fractions : (3,) float
        Train, validation, test fractions (non-negative, summing to 1).

    Returns
    -------
    list of CatalogObject
        The same objects in the same order with ``split`` set. Every object is in exactly one
        split; a set with >= 3 objects has each split (see :func:`_split_counts` for fewer).
    """
    fractions = np.asarray(fractions, dtype=np.float64)
    if fractions.shape != (3,) or np.any(fractions < 0) or not np.isclose(fractions.sum(), 1.0):
        raise InputError("fractions", f"need three non-negative fractions summing to 1, got {fractions.tolist()}")
    split_of: dict[str, str] = {}
    for object_set in sorted({o.object_set for o in objects}):
        ids = sorted(o.object_id for o in objects if o.object_set == object_set)
        order = np.random.default_rng([seed, SETS.index(object_set)]).permutation(len(ids))
        labels = np.repeat(SPLITS, _split_counts(len(ids), fractions))
        split_of.update({ids[j]: str(label) for j, label in zip(order, labels)})
    return [replace(o, split=split_of[o.object_id]) for o in objects]


