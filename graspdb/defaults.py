"""Request defaults and limits: the one source the API schemas, the CLI and the workers read.

A leaf module (imports nothing of the project), so every layer may read it. Defaults are what a
robot gets unasked; limits bound the work one request may ask for (the API answers 422 past
them).
"""
#: Grasps returned by classify and plan, best first.
DEFAULT_TOP_K = 10
#: Prototype fits returned, best first.
DEFAULT_PROTOTYPES_TOP_K = 5
#: Template origins sampled on the objects of a scene (each × 8 rolls × 2 stand-offs).
DEFAULT_CANDIDATES = 200
#: Retrieved exemplars listed per grasp.
DEFAULT_EXEMPLARS = 500
#: Points sampled from a retrieval's shape distribution.
DEFAULT_SAMPLE_POINTS = 0
#: Seed of RANSAC, subsampling and the annealing.
DEFAULT_SEED = 0

#: Client grasp poses one request may send.
MAX_GRASPS = 1000
#: Grasps one classify request may ask back.
MAX_CLASSIFY_TOP_K = MAX_GRASPS * 16
#: Template origins one request may ask for.
MAX_CANDIDATES = 5000
#: Shape-distribution points one retrieval may ask for.
MAX_SAMPLE_POINTS = 100_000
#: Exemplars one retrieval may list per grasp.
MAX_EXEMPLARS = 10_000
#: Grasps one plan may return.
MAX_PLAN_TOP_K = 1000
#: Prototype fits one request may ask back.
MAX_PROTOTYPES_TOP_K = 100
