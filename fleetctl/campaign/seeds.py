"""Reproducible per-trial seeds: trial k of a campaign with seed S always gets the same seed,
whatever the number of workers, the order in which trials finish, or a resume."""

from __future__ import annotations

import numpy as np


def trial_seed(campaign_seed: int, trial: int) -> int:
    """A 63-bit seed for trial ``trial`` derived with numpy's SeedSequence([campaign_seed, trial])."""
    ss = np.random.SeedSequence([int(campaign_seed) & 0xFFFFFFFFFFFFFFFF, int(trial)])
    lo, hi = (int(x) for x in ss.generate_state(2, dtype=np.uint32))
    return (lo | (hi << 32)) >> 1
