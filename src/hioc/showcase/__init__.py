"""Pictures of worlds and graphs, one module each (``hioc show NAME``; listed in :mod:`hioc.runs.registry`)."""
