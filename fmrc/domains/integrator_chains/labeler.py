"""Labels of the output: which goal and obstacle regions (closed sets) contain y."""

from __future__ import annotations

import numpy as np

from .instance import ProblemInstance


class Labeler:
    def __init__(self, instance: ProblemInstance):
        self._regions = [(r.label, r.poly.H, r.poly.K) for r in instance.goals + instance.obstacles]
        self._n = instance.n

    def labels(self, x: np.ndarray) -> list[str]:
        y = np.asarray(x)[: self._n]
        return [label for label, H, K in self._regions if np.all(H @ y <= K + 1e-9)]
