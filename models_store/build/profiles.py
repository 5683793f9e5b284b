"""Store build profiles: how many objects, poses, views and grasps a build makes.

``tiny`` is for tests and CI, ``small`` is the default for running the service, ``full`` is for
the evaluations (≥ 200 objects; keep it out of CI), ``large`` (1,024 objects) for a cluster
build. Build-time targets and why each profile is its size: docs/methods/store.md "Profiles".
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

from models_store.errors import GraspdbError


@dataclass(frozen=True)
class Profile:
    """Size of a store build.

    Attributes
    ----------
    name : str
    n_objects : int
        Procedural catalog objects (imported meshes come on top).
    n_poses : int
        Stable resting poses per object (most probable first).
    views_per_pose : int
        Rendered viewpoints per resting pose.
    points_per_view : int
        Template origins sampled on the observed object surface of each view; each gives
        ``n_rolls`` templates and ``n_rolls × len(standoffs)`` grasps.
    n_perturbations : int
        Perturbed poses per grasp for the robustness label.
    prototype_examples : int
        Grasp examples per preshape the prototype dictionary learns from, 4 on each of
        ``prototype_examples / 4`` train objects ([Detry13] §IV-A: 32 on 8 objects); each gives
        up to 3 part candidates.
    seed : int
        Master seed; every object's generator derives from it.
    """

    name: str
    n_objects: int
    n_poses: int
    views_per_pose: int
    points_per_view: int
    n_perturbations: int = 8
    prototype_examples: int = 64
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


PROFILES: dict[str, Profile] = {
    "tiny": Profile("tiny", n_objects=16, n_poses=1, views_per_pose=2, points_per_view=40, prototype_examples=32),
    # 64 origins a view: enough that thin parts (handles, rims) get a few candidates in every view
    "small": Profile("small", n_objects=64, n_poses=2, views_per_pose=2, points_per_view=64, prototype_examples=64),
    # 240 objects, the small profile's views: the object count is what [Bohg16]'s tables need at
    # scale; why not more views: docs/methods/store.md "Profiles".
    "full": Profile("full", n_objects=240, n_poses=2, views_per_pose=2, points_per_view=64, prototype_examples=128),
    # for a cluster (--cluster): full's per-object work on 1,024 objects; its time for N workers is
    # estimated in docs/methods/store.md "Profiles" (not built on the two-core machine).
    "large": Profile("large", n_objects=1024, n_poses=2, views_per_pose=2, points_per_view=64,
                     prototype_examples=128),
}


def get_profile(name: str) -> Profile:
    """The named profile; a clear error for an unknown name."""
    try:
        return PROFILES[name]
    except KeyError:
        raise GraspdbError(f"unknown store profile {name!r}; choose one of {', '.join(PROFILES)}") from None


#: Sizes of the ``fusion`` store stage (models_store/build/fusion.py) per profile: stored views of
#: train objects used for the calibrations (the small profile's train objects have 4 views
#: each), views of validation objects the prototype fit is calibrated on, exemplar rows
#: fitted/scored for the classifier's confidence, and views of validation objects the score
#: model is fitted on (every one the small store has). Kept out of
#: :class:`Profile` so adding them does not change the per-object build hash.
FUSION_SIZES: dict[str, dict[str, int]] = {
    "tiny": {"views": 16, "prototype_views": 8, "classify_rows": 4000, "score_views": 8},
    "small": {"views": 200, "prototype_views": 48, "classify_rows": 20000, "score_views": 48},
    "full": {"views": 900, "prototype_views": 160, "classify_rows": 60000, "score_views": 160},
    "large": {"views": 900, "prototype_views": 160, "classify_rows": 60000, "score_views": 160},
}
