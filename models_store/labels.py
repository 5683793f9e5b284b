"""The labeller's parameters: what a store's labels mean, read from its manifest by every method."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from models_store.errors import InputError


@dataclass(frozen=True)
class LabelParams:
    """Labelling parameters (stored in the manifest with the gripper).

    Parameters
    ----------
    friction : float
        Coulomb friction coefficient μ of the finger pads on the object.
    density : float
        Uniform object density, kg/m³.
    n_perturbations : int
        Perturbed poses per grasp besides the nominal one.
    sigma_translation : float
        Per-axis standard deviation of the TCP translation perturbation, metres.
    sigma_rotation_deg : float
        Standard deviation of each axis-angle component of the rotation about the TCP, degrees.
    success_threshold : float
        Label = 1 iff the success probability is at least this.
    table_clearance : float
        Where the guarded approach stops: every corner of the open hand this high above the
        table, metres (:mod:`workers.shared.execution`).
    collision_spacing : float
        Grid spacing of the collision segments, metres (walls this thick are always found).
    pad_rays : (int, int)
        Closing rays per finger pad across y and along z.
    patch_tolerance : float
        Pad rays hitting within this of the first contact form the contact patch, metres.
    patch_radius_range : (float, float)
        Clip range of the soft-finger patch radius, metres.
    pad_compliance : float
        Depth of the finger pads' elastic layer, metres (Step 2, compliant pads); 0: rigid pads.
    """

    friction: float = 0.5
    density: float = 500.0
    n_perturbations: int = 8
    sigma_translation: float = 0.002
    sigma_rotation_deg: float = 2.0
    success_threshold: float = 0.5
    table_clearance: float = 0.003
    collision_spacing: float = 0.0025
    pad_rays: tuple[int, int] = (3, 5)
    patch_tolerance: float = 0.001
    patch_radius_range: tuple[float, float] = (0.002, 0.010)
    pad_compliance: float = 0.0

    def __post_init__(self) -> None:
        positive = ("friction", "density", "collision_spacing", "patch_tolerance")
        for name in positive:
            if not np.isfinite(getattr(self, name)) or getattr(self, name) <= 0:
                raise InputError(name, f"must be a finite number > 0, got {getattr(self, name)!r}")
        for name in ("sigma_translation", "sigma_rotation_deg"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise InputError(name, f"must be a finite number >= 0, got {getattr(self, name)!r}")
        if int(self.n_perturbations) != self.n_perturbations or self.n_perturbations < 0:
            raise InputError("n_perturbations", f"must be an integer >= 0, got {self.n_perturbations!r}")
        if not 0.0 < self.success_threshold <= 1.0:
            raise InputError("success_threshold", f"must be in (0, 1], got {self.success_threshold!r}")
        for name in ("table_clearance", "pad_compliance"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise InputError(name, f"must be a finite number >= 0, got {getattr(self, name)!r}")
        if len(self.pad_rays) != 2 or min(self.pad_rays) < 1:
            raise InputError("pad_rays", f"must be two integers >= 1, got {self.pad_rays!r}")
        lo, hi = self.patch_radius_range
        if not 0.0 < lo <= hi:
            raise InputError("patch_radius_range", f"must satisfy 0 < min <= max, got {self.patch_radius_range!r}")

    def to_dict(self) -> dict:
        """JSON-ready dict of every parameter (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "LabelParams":
        """The parameters of a :meth:`to_dict` dict (a store manifest's ``labeller``); a field it
        lacks (a store built before the field existed) takes its default."""
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def pads_name(compliance: float) -> str:
    """``"rigid pads"`` for ``compliance`` 0, else ``"2 mm pads"`` (``compliance`` in metres)."""
    return f"{1e3 * compliance:g} mm pads" if compliance else "rigid pads"

