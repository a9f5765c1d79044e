"""Shared pytest configuration: headless plotting and no model downloads."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# Meshcat stays available; any other network access by Drake (model downloads) is refused.
os.environ.setdefault("DRAKE_ALLOW_NETWORK", "meshcat")
