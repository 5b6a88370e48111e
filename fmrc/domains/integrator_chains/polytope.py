"""Convex polytopes {y : H y <= K}, as the reference writes them (``{"H": [[...]], "K": [...]}``).

Tolerances are in output units, whatever the scale of the rows as written: every
comparison with a tolerance uses the unit rows ``Hn y <= Kn`` (each row divided
by its Euclidean norm, so ``Hn y - Kn`` is the signed distance to the face's
hyperplane).  The checker, the oracle, the runner's U check and the labels all
go through ``Hn``/``Kn`` or ``contains``, so multiplying a row by 1000 or 1e-3
changes no verdict.  ``H``/``K`` stay as written (they are recorded verbatim).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

# closed sets: a point within this distance (output units) of the set is inside,
# which absorbs rounding of the file's decimals
TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class Polytope:
    H: np.ndarray  # (rows, dim)
    K: np.ndarray  # (rows,)

    def __post_init__(self) -> None:
        H = np.asarray(self.H, dtype=float)
        K = np.asarray(self.K, dtype=float).reshape(-1)
        if H.ndim != 2:
            raise ValueError(f"H must be a matrix (list of rows), got shape {H.shape}")
        if H.shape[0] != K.shape[0]:
            raise ValueError(f"H has {H.shape[0]} rows but K has {K.shape[0]} entries")
        if not (np.all(np.isfinite(H)) and np.all(np.isfinite(K))):
            raise ValueError("H and K must be finite numbers")
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "K", K)

    @property
    def dim(self) -> int:
        return int(self.H.shape[1])

    @classmethod
    def box(cls, lower: np.ndarray | list[float], upper: np.ndarray | list[float]) -> Polytope:
        """The reference's row order: for each axis j, -y_j <= -lower_j then y_j <= upper_j."""
        lo = np.asarray(lower, dtype=float)
        hi = np.asarray(upper, dtype=float)
        d = lo.size
        H = np.zeros((2 * d, d))
        K = np.zeros(2 * d)
        for j in range(d):
            H[2 * j, j], K[2 * j] = -1.0, -lo[j]
            H[2 * j + 1, j], K[2 * j + 1] = 1.0, hi[j]
        return cls(H, K)

    @classmethod
    def from_json(cls, obj: object, what: str = "polytope") -> Polytope:
        if not isinstance(obj, dict) or "H" not in obj or "K" not in obj:
            raise ValueError(f"{what} must be an object with keys H and K")
        H, K = obj["H"], obj["K"]
        if not isinstance(H, list) or not all(isinstance(r, list) for r in H):
            raise ValueError(f"{what}: H must be a list of rows")
        if len({len(r) for r in H}) > 1:
            raise ValueError(f"{what}: rows of H have different lengths")
        try:
            return cls(np.array(H, dtype=float), np.array(K, dtype=float))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{what}: {exc}") from None

    def to_json(self) -> dict:
        return {"H": self.H.tolist(), "K": self.K.tolist()}

    @cached_property
    def _unit(self) -> tuple[np.ndarray, np.ndarray]:
        norms = np.linalg.norm(self.H, axis=1)
        norms[norms == 0] = 1.0  # 0·y <= k: nothing to scale
        return self.H / norms[:, None], self.K / norms

    @property
    def Hn(self) -> np.ndarray:
        """Rows of H scaled to unit length (zero rows unchanged)."""
        return self._unit[0]

    @property
    def Kn(self) -> np.ndarray:
        """K scaled with the rows of ``Hn``."""
        return self._unit[1]

    def excess(self, y: np.ndarray) -> np.ndarray:
        """max_f (Hn y − Kn) per point of ``y`` (..., dim): > 0 outside, the distance to the
        farthest violated face's hyperplane."""
        return (np.asarray(y, dtype=float) @ self.Hn.T - self.Kn).max(axis=-1)

    def contains(self, y: np.ndarray | list[float], tol: float = TOLERANCE) -> bool:
        """y is in the closed polytope, up to ``tol`` in output units."""
        if self._axis_faces is not None and isinstance(y, np.ndarray) and y.shape == (self.dim,):
            return self.contains_values(y.tolist(), tol)  # the runner's U check, at every step
        return self._contains_by_product(y, tol)

    def _contains_by_product(self, y: np.ndarray | list[float], tol: float) -> bool:
        return bool(np.all(self.Hn @ np.asarray(y, dtype=float) <= self.Kn + tol))

    def contains_values(self, values: list[float], tol: float = TOLERANCE) -> bool:
        """``contains`` of a point given as ``dim`` floats (the labels test one point against every
        region: converted once)."""
        faces = self._axis_faces
        if faces is None or len(values) != self.dim or not all(map(math.isfinite, values)):
            return self._contains_by_product(values, tol)
        return all((values[j] if positive else -values[j]) <= k + tol for j, positive, k in faces)

    @cached_property
    def _axis_faces(self) -> tuple[tuple[int, bool, float], ...] | None:
        """(axis j, whether the unit row is +e_j, its Kn) of each row when every unit row is ±e_j
        exactly (boxes, the common case) and the dimension is small, else None.  For finite y the
        row's product ``Hn y`` is then ±y_j exactly (the other terms are zeros), so comparing floats
        gives the verdict of the matrix product, without numpy's cost per call on a few numbers.
        Not ``box_bounds``: that merges the rows of an axis and divides K by H as written, while
        this must compare row by row with ``Kn`` as the product does."""
        if self.dim > 16:
            return None
        faces = []
        for row, k in zip(self.Hn.tolist(), self.Kn.tolist()):
            nonzero = [j for j, h in enumerate(row) if h != 0.0]
            if len(nonzero) != 1 or abs(row[nonzero[0]]) != 1.0:
                return None
            faces.append((nonzero[0], row[nonzero[0]] > 0, k))
        return tuple(faces)

    def box_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(lower, upper) if every row is a multiple of ±e_j (an axis-aligned box), else None.

        A zero row 0·y <= k is vacuous when k >= 0 and makes the set empty when k < 0
        (then lower > upper on axis 0); empty boxes come back with lower > upper."""
        bounds = self._box_bounds
        return None if bounds is None else (bounds[0].copy(), bounds[1].copy())

    @cached_property
    def _box_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        d = self.dim
        lo = np.full(d, -math.inf)
        hi = np.full(d, math.inf)
        for row, k in zip(self.H, self.K):
            nz = np.flatnonzero(row)
            if nz.size == 0:
                if k < 0:
                    lo[0], hi[0] = math.inf, -math.inf
                continue
            if nz.size != 1:
                return None
            j = nz[0]
            if row[j] > 0:
                hi[j] = min(hi[j], k / row[j])
            else:
                lo[j] = max(lo[j], k / row[j])
        return lo, hi

    def pull_inside(self, u: np.ndarray) -> np.ndarray:
        """A point of the polytope near ``u``: clipped per axis for a box, else scaled toward 0.

        Scaling needs 0 inside (true of every input set U the rules use); if it is
        not, the point is returned unchanged and the caller still records the violation.
        """
        u = np.asarray(u, dtype=float)
        bounds = self.box_bounds()
        if bounds is not None:
            return np.clip(u, *bounds)
        if not self.contains(np.zeros(self.dim)):
            return u
        Hu = self.H @ u
        over = Hu > self.K
        if not np.any(over):
            return u
        scale = float(np.min(np.where(over, self.K / np.where(Hu == 0, 1, Hu), 1.0)))
        return u * max(0.0, min(1.0, scale))
