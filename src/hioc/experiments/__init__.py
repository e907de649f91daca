"""Experiments of the papers, one module each (``hioc reproduce NAME``; listed in :mod:`hioc.runs.registry`)."""
