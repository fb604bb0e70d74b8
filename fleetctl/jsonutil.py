"""JSON output shared by the commands that write summaries (sim, replay)."""

from __future__ import annotations

import math

import numpy as np


def json_safe(x):
    """JSON-safe copy of ``x``: numpy arrays -> lists, numpy scalars -> Python, non-finite
    floats -> None, dict keys -> str."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x
