"""Error types shared by the store, the algorithms, the CLI and the API.

They sit at the bottom of the dependency chain (``api -> workers -> models_store``) so every
layer can raise and catch them. Each names *what* was wrong (a field, a file) so the CLI can
print it and the API can answer 4xx with it.
"""
from __future__ import annotations


class GraspdbError(ValueError):
    """Base class: a problem the caller can fix (bad input, bad file), never a bug."""


class InputError(GraspdbError):
    """Bad client input. ``field`` names the offending field (dotted path), e.g. ``cloud.points``."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


class StoreError(GraspdbError):
    """A store directory that is missing, half-written, tampered or of another format."""


class MeshImportError(GraspdbError):
    """A mesh file that cannot become a watertight, metre-scale catalog object."""

    def __init__(self, path: str, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem


class GripperError(GraspdbError):
    """A gripper description with missing, non-numeric or non-positive dimensions."""
