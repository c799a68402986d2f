"""Wall time per named stage of training, for the training benchmark.

The epoch loop and :func:`gatgs_ros.training.samples.make_batch` wrap each
stage in ``with timer("stage"):``; a disabled timer costs one attribute test,
so the same loop serves training and the benchmark (``bench/training.py``).
"""

from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager
from typing import Dict, Iterator


class StageTimer:
    """Accumulated seconds per stage name."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.seconds: Dict[str, float] = defaultdict(float)

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        """Time the ``with`` block under ``stage`` (nothing when disabled)."""
        if not self.enabled:
            yield
            return
        began = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] += time.perf_counter() - began
