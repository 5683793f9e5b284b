"""The model stages of a store build, run in order after the exemplars are consolidated.

Each stage fits what one capability serves from and writes it under its own sub-directory of
the store; :func:`models_store.build.pipeline.build_store` checksums those files into the manifest.
"""
from __future__ import annotations

from models_store.build.affordance import affordance_stage
from models_store.build.forests import forests_stage
from models_store.build.fusion import fusion_stage
from models_store.build.prototypes import prototypes_stage

#: Revision of each stage's own code, beside the store's ``BUILD_REVISION``: bump a stage's when
#: only what it writes changes, and a resumed build reruns that stage and those that read it (DEPENDS).
REVISIONS: dict[str, int] = {"affordance": 0, "forests": 2, "prototypes": 0, "fusion": 3}

#: Earlier stages whose output a stage reads: a stage reruns when one of them did (its key holds
#: their input hashes). The fusion stage plans with the served forests, prototypes and history model.
DEPENDS: dict[str, tuple[str, ...]] = {"fusion": ("affordance", "forests", "prototypes")}

#: In build order. A partial store serves each kind once its stage is in (docs/service.md): the
#: forests first, so `make run` answers classify and retrieve before the other stages are fitted.
STAGES: list = [
    ("forests", forests_stage),
    ("affordance", affordance_stage),
    ("prototypes", prototypes_stage),
    ("fusion", fusion_stage),
]
