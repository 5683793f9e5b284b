"""What a plan request may ask for, importable without the planner's numerics (the API uses it).

:data:`REPRESENTATIONS` names every representation :data:`workers.fusion.representations.BUILDERS`
builds (a test keeps the two equal): a new representation is one name here and one builder
there.
"""
REPRESENTATIONS: tuple[str, ...] = ("cluster", "recognition", "classify", "prototypes", "history")
