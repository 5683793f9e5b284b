"""The model stages of a store build, run in order after the exemplars are consolidated.

Each stage fits what one capability serves from and writes it under its own sub-directory of
the store; :func:`models_store.build.build_store` checksums those files into the manifest.
"""
from __future__ import annotations

from workers.affordance.artifacts import affordance_stage
from workers.forest_stage import forests_stage
from workers.fusion.stage import fusion_stage
from workers.prototypes.artifacts import prototypes_stage

STAGES: list = [
    ("affordance", affordance_stage),
    ("forests", forests_stage),
    ("prototypes", prototypes_stage),
    ("fusion", fusion_stage),
]
