"""Parameterised parallel-jaw gripper: dimensions, collision boxes and pre-grasp poses.

Hand frame (docs/methods/shared.md § The hand): the origin is the TCP, the centre of the finger
pads; +z is the approach direction, +x the closing direction, y = z × x. Open to an aperture
``a``, the fingers' inner faces are at x = ±a/2 and span z ∈ [−L/2, +L/2] (L the finger length);
the palm box lies behind them, z ∈ [−L/2 − palm_depth, −L/2], across the fully open fingers.

A gripper description file (YAML or JSON) must give the five hand dimensions (``max_aperture``,
``finger_width``, ``finger_thickness``, ``finger_length``, ``palm_depth``); lengths are metres in
(0, 1] (a value above 1 m is almost always a file written in millimetres).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import yaml

from models_store.errors import GripperError

REQUIRED = ("max_aperture", "finger_width", "finger_thickness", "finger_length", "palm_depth")
_LENGTHS = REQUIRED + ("palm_width", "pregrasp_clearance")
_MAX_LENGTH = 1.0


@dataclass(frozen=True)
class Gripper:
    """A parallel-jaw hand (all lengths metres, force newtons).

    Parameters
    ----------
    max_aperture : float
        Largest opening between the fingers' inner faces.
    finger_width : float
        Finger extent along the hand's y axis.
    finger_thickness : float
        Finger extent along x (closing direction).
    finger_length : float
        Finger extent along z (approach direction); the pads are centred on the TCP.
    palm_depth : float
        z thickness of the palm box behind the fingers.
    palm_width : float, optional
        y extent of the palm box; ``finger_width`` when not given.
    grip_force : float
        Closing force of each jaw when the fingers stall on an object.
    pregrasp_clearance : float
        Gap between the finger tips and the template origin at the pre-grasp.

    Raises
    ------
    GripperError
        A dimension that is not a finite number in (0, 1] m (force: finite and > 0).
    """

    max_aperture: float = 0.085
    finger_width: float = 0.02
    finger_thickness: float = 0.01
    finger_length: float = 0.045
    palm_depth: float = 0.02
    palm_width: float | None = None
    grip_force: float = 40.0
    pregrasp_clearance: float = 0.01

    def __post_init__(self) -> None:
        if self.palm_width is None:
            object.__setattr__(self, "palm_width", self.finger_width)
        for f in fields(self):
            object.__setattr__(self, f.name, _checked(f.name, getattr(self, f.name)))

    @classmethod
    def from_dict(cls, d: dict, source: str | None = None) -> "Gripper":
        """Build a gripper from a mapping (a parsed file, or :meth:`to_dict` output).

        Parameters
        ----------
        d : dict
            Field name -> value. The five hand dimensions of ``REQUIRED`` must be present.
        source : str, optional
            File the mapping came from; prefixed to every error message.

        Raises
        ------
        GripperError
            Not a mapping, unknown or missing keys, or an invalid value (the field is named).
        """
        prefix = f"{source}: " if source else ""
        if not isinstance(d, dict):
            raise GripperError(f"{prefix}a gripper description must be a mapping of dimensions")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise GripperError(
                f"{prefix}unknown gripper field(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        missing = [k for k in REQUIRED if k not in d or d[k] is None]
        if missing:
            raise GripperError(f"{prefix}missing gripper dimension(s): {', '.join(missing)}")
        try:
            return cls(**d)
        except GripperError as e:
            raise GripperError(f"{prefix}{e}") from None

    @classmethod
    def from_file(cls, path: str | Path) -> "Gripper":
        """Load a gripper from a ``.yaml``/``.yml`` or ``.json`` file (see :meth:`from_dict`).

        Raises
        ------
        GripperError
            ``"{path}: ..."``: unreadable, unparsable, unsupported suffix or invalid content.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".yaml", ".yml", ".json"):
            raise GripperError(f"{path}: unsupported gripper file type {suffix!r} (use .yaml, .yml or .json)")
        try:
            text = path.read_text()
        except OSError as e:
            raise GripperError(f"{path}: cannot read: {e.strerror or e}") from None
        try:
            d = json.loads(text) if suffix == ".json" else yaml.safe_load(text)
        except (json.JSONDecodeError, yaml.YAMLError) as e:
            raise GripperError(f"{path}: not valid {'JSON' if suffix == '.json' else 'YAML'}: {e}") from None
        return cls.from_dict(d, source=str(path))

    def to_dict(self) -> dict:
        """All fields as plain floats (``palm_width`` resolved): the store manifest entry."""
        return {k: float(v) for k, v in asdict(self).items()}

    def boxes(self, aperture: float | None = None) -> np.ndarray:
        """Axis-aligned boxes of the hand in the hand frame.

        Parameters
        ----------
        aperture : float, optional
            Opening between the inner faces (metres); ``max_aperture`` when not given.

        Returns
        -------
        (3, 2, 3) float, metres, hand frame
            ``[box, (min corner, max corner), xyz]`` for [finger at −x, finger at +x, palm].
        """
        a = self.max_aperture if aperture is None else float(aperture)
        half_l, half_w, t = self.finger_length / 2, self.finger_width / 2, self.finger_thickness
        outer = self.max_aperture / 2 + t
        return np.array(
            [
                [[-a / 2 - t, -half_w, -half_l], [-a / 2, half_w, half_l]],
                [[a / 2, -half_w, -half_l], [a / 2 + t, half_w, half_l]],
                [[-outer, -self.palm_width / 2, -half_l - self.palm_depth], [outer, self.palm_width / 2, -half_l]],
            ]
        )

    def approach_distance(self, standoff: float | np.ndarray) -> float | np.ndarray:
        """Travel along +z from the pre-grasp to the closing pose (metres).

        With the TCP ``standoff`` behind the template origin at closing, backing off by
        ``standoff + finger_length/2 + pregrasp_clearance`` leaves the finger tips
        ``pregrasp_clearance`` in front of the template origin, i.e. just outside the
        observed surface, whatever the stand-off.
        """
        return np.asarray(standoff, dtype=np.float64) + self.finger_length / 2 + self.pregrasp_clearance

    def pregrasp(self, poses: np.ndarray, standoff: float | np.ndarray) -> np.ndarray:
        """Pre-grasp poses: the closing poses backed off along their own −z.

        Parameters
        ----------
        poses : (..., 4, 4) float
            Hand frames at closing.
        standoff : float or (...) float, metres
            TCP depth behind the template origin of each pose.

        Returns
        -------
        (..., 4, 4) float
            Same orientation, TCP moved by ``-approach_distance(standoff) * z``.
        """
        poses = np.asarray(poses, dtype=np.float64)
        out = poses.copy()
        back = np.asarray(self.approach_distance(standoff))[..., None]
        out[..., :3, 3] -= back * poses[..., :3, 2]
        return out


def _checked(name: str, value) -> float:
    """``value`` as a float, or GripperError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise GripperError(f"{name}: must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise GripperError(f"{name}: must be a finite number > 0, got {value!r}")
    if name in _LENGTHS and v > _MAX_LENGTH:
        raise GripperError(f"{name}: {v} m is larger than {_MAX_LENGTH} m; lengths are in metres, not millimetres")
    return v
