"""Template classification and shape retrieval [Bohg16]."""
