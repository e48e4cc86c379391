"""How values are shown to a person, the same in the live view (rerun_logger), the figures and vibsync-status.

The phase difference alpha = phi2 - phi1 is shown in PHASE_VIEW = [-pi/2, 3 pi/2): both locked states
lie inside, the undesired alpha = 0 and the desired alpha = pi (eq 3.4), so neither is drawn on an edge
or as two traces, and a slip (a full turn) wraps at 3 pi/2, between them.
"""
from __future__ import annotations

import math

import numpy as np

PHASE_VIEW = (-0.5 * math.pi, 1.5 * math.pi)
"""[rad] the range alpha is shown in."""


def phase_in_view(alpha):
    """alpha [rad] (a number or an array) in PHASE_VIEW."""
    return np.mod(np.asarray(alpha, dtype=float) - PHASE_VIEW[0], 2.0 * math.pi) + PHASE_VIEW[0]
