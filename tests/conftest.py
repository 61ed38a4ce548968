"""Shared fixtures."""

from __future__ import annotations

import os

os.environ.setdefault("ALLOGRID_NO_PROGRESS", "1")
