"""The road frame as a formation sees it every step: network coordinates to route
coordinates, compiled where numba is (roadjit.py, the same bits as RoadFrame's NumPy)."""

from __future__ import annotations

import numpy as np

from ..road import RoadFrame

try:  # compiled road maps for the per-step pose and observation (numba)
    from .. import roadjit
except ImportError:  # pragma: no cover - without numba
    roadjit = None

#: Below this speed a formation vehicle's heading follows the road rather than its
#: velocity [m/s].
HEADING_MIN_SPEED_MPS = 0.5


def to_road(road: RoadFrame, X, Y) -> tuple[np.ndarray, np.ndarray]:
    """``RoadFrame.to_road`` of 1-D arrays of network coordinates."""
    return roadjit.to_road(road, X, Y) if roadjit is not None else road.to_road(X, Y)
