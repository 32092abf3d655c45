"""The action space of the PPC envs: normalised actions <-> the law's gains (a, c, w2), and the
projection of gains that would put the law outside its domain at once."""

from __future__ import annotations

import numpy as np

from ppc_gym.control.law import chis as chi_at  # chi per joint, guarded (the env's name)
from ppc_gym.control.law import lambda2

GAINS = ("a", "c", "w2")
DEFAULT_RANGES = {"a": (1.0, 100.0), "c": (1.0, 300.0), "w2": (0.5, 20.0)}
_GRID = np.linspace(-1.0, 1.0, 401)  # coarse search of the projection, refined around the best point


def _range(value, n: int, name: str) -> np.ndarray:
    """A (low, high) pair, or one per joint, as an array (n, 2) with 0 < low < high."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (low, high) or {n} such pairs of numbers, got {value!r}") from None
    if arr.shape == (2,):
        arr = np.tile(arr, (n, 1))
    if arr.shape != (n, 2):
        raise ValueError(f"{name} must be (low, high) or {n} such pairs, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr[:, 0] <= 0) or np.any(arr[:, 1] <= arr[:, 0]):
        raise ValueError(f"{name} needs finite 0 < low < high for every joint, got {arr.tolist()}")
    return arr


class GainSpace:
    """Action x in [-1, 1]^(3n), ordered (a_1..a_n, c_1..c_n, w2_1..w2_n), on log scales:
    gain = exp(log(low) + (x + 1) / 2 * log(high / low)), so x = -1 is low and x = 1 is high."""

    def __init__(self, n: int, a_range=None, c_range=None, w2_range=None):
        self.n = int(n)
        given = {"a": a_range, "c": c_range, "w2": w2_range}
        self.ranges = {
            g: _range(DEFAULT_RANGES[g] if given[g] is None else given[g], self.n, f"{g}_range") for g in GAINS
        }
        self._log_low = {g: np.log(r[:, 0]) for g, r in self.ranges.items()}
        self._log_span = {g: np.log(r[:, 1]) - np.log(r[:, 0]) for g, r in self.ranges.items()}

    def to_gains(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """The gains of action x: `value` of each gain, computed for the three as one (3, n) array."""
        x = np.asarray(x, dtype=float).reshape(3, self.n)
        _, _, log_low, log_span = self._stacked
        gains = np.exp(log_low + 0.5 * (x + 1.0) * log_span)
        return {g: gains[i].copy() for i, g in enumerate(GAINS)}

    def to_action(self, gains: dict) -> np.ndarray:
        """The action of the given gains (each clipped into its range). The three gains go as one
        (3, n) array (the env calls this every decision, and a numpy call costs about a microsecond);
        elementwise the same operations as `_coord`."""
        low, high, log_low, log_span = self._stacked
        rows = [np.asarray(gains[g], dtype=float) for g in GAINS]
        if all(row.shape == (self.n,) for row in rows):  # the env's case; broadcast_to costs ~6 us a call
            value = np.clip(np.array(rows), low, high)
        else:
            value = np.clip(np.stack([np.broadcast_to(row, (self.n,)) for row in rows]), low, high)
        return np.clip(2.0 * (np.log(value) - log_low) / log_span - 1.0, -1.0, 1.0).reshape(-1)

    @property
    def _stacked(self) -> tuple[np.ndarray, ...]:
        """(low, high, log low, log span), each (3, n) in the order of GAINS."""
        if getattr(self, "_stacked_cache", None) is None:
            self._stacked_cache = tuple(
                np.stack([column[g] for g in GAINS])
                for column in (
                    {g: r[:, 0] for g, r in self.ranges.items()},
                    {g: r[:, 1] for g, r in self.ranges.items()},
                    self._log_low,
                    self._log_span,
                )
            )
        return self._stacked_cache

    def value(self, g: str, x) -> np.ndarray:
        """Gain g (per joint) at action coordinates x."""
        return np.exp(self._log_low[g] + 0.5 * (np.asarray(x) + 1.0) * self._log_span[g])

    def _coord(self, g: str, value) -> np.ndarray:
        return np.clip(2.0 * (np.log(value) - self._log_low[g]) / self._log_span[g] - 1.0, -1.0, 1.0)

    def project(
        self, x: np.ndarray, alpha_dq: np.ndarray, chi: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Nearest action (Euclidean, in action coordinates) whose gains keep the law inside its domain.

        The new gains take effect at a state where lambda2_j = alpha dq_j + a_j chi_j; the action is
        admissible when |lambda2_j| <= margin * w2_j. c does not enter, and each joint is a 2-D problem
        in (x_a, x_w2): for a given x_a the nearest admissible x_w2 is max(x_w2, g(x_a)) with g the
        coordinate of |lambda2| / margin, so a 1-D search over x_a (grid, then a finer grid) gives the
        nearest point. Returns (projected action, per-joint bool: changed). A joint for which no gain in
        range is admissible gets the safest action there is: the a of smallest |lambda2| with w2 at its
        top; the law then flags the violation itself.
        """
        x = np.array(x, dtype=float).reshape(3, self.n)
        need = np.abs(lambda2(alpha_dq, self.value("a", x[0]), chi)) / margin
        changed = need > self.value("w2", x[2])  # all joints at once: most actions need no projection
        for j in np.flatnonzero(changed):
            x[0, j], x[2, j] = self._nearest(j, x[0, j], x[2, j], alpha_dq[j], chi[j], margin)
        return x.reshape(-1), changed

    def _needed_w2_coord(self, j: int, xa, alpha_dq: float, chi: float, margin: float) -> np.ndarray:
        a = np.exp(self._log_low["a"][j] + 0.5 * (np.asarray(xa) + 1.0) * self._log_span["a"][j])
        need = np.abs(lambda2(alpha_dq, a, chi)) / margin
        with np.errstate(divide="ignore"):
            return 2.0 * (np.log(need) - self._log_low["w2"][j]) / self._log_span["w2"][j] - 1.0

    def _nearest(self, j, xa, xw, alpha_dq, chi, margin) -> tuple[float, float]:
        """_nearest_numpy's search with its arithmetic compiled (ppc_gym.envs._accounting) around
        numpy's exp and log (numba's differ in the last bit on some values): the same point, in a
        quarter of the time; _nearest_numpy where numba is missing."""
        kernels = _projection_kernels()
        if kernels is None:
            return self._nearest_numpy(j, xa, xw, alpha_dq, chi, margin)
        log_low_a, span_a = self._log_low["a"][j], self._log_span["a"][j]
        log_low_w, span_w = self._log_low["w2"][j], self._log_span["w2"][j]
        cand, exponent, need = np.empty(_GRID.size + 1), np.empty(_GRID.size + 1), np.empty(_GRID.size + 1)
        best = None
        for grid in (_GRID, None):
            if grid is None:  # refine: a 401-point grid over the neighbourhood of the coarse optimum
                step = _GRID[1] - _GRID[0]
                grid = np.clip(np.linspace(best[0] - step, best[0] + step, 401), -1.0, 1.0)
            kernels.grid_exponents(grid, xa, log_low_a, span_a, cand, exponent)
            kernels.grid_needs(np.exp(exponent), alpha_dq, chi, margin, need)
            with np.errstate(divide="ignore"):
                log_need = np.log(need)
            admissible, i, w = kernels.nearest_on_grid(cand, log_need, xa, xw, log_low_w, span_w)
            if not admissible:  # nothing in range is admissible: the least bad a, w2 at its top
                return float(cand[i]), 1.0
            best = (float(cand[i]), float(w))
        return best

    def _nearest_numpy(self, j, xa, xw, alpha_dq, chi, margin) -> tuple[float, float]:
        """The search of `project` for joint j in numpy: the reference of _nearest."""
        best = None
        for grid in (_GRID, None):
            if grid is None:  # refine: a 401-point grid over the neighbourhood of the coarse optimum
                step = _GRID[1] - _GRID[0]
                grid = np.clip(np.linspace(best[0] - step, best[0] + step, 401), -1.0, 1.0)
            cand_a = np.append(grid, xa)
            cand_w = np.maximum(xw, self._needed_w2_coord(j, cand_a, alpha_dq, chi, margin))
            ok = cand_w <= 1.0
            if not ok.any():  # nothing in range is admissible: the least bad a, w2 at its top
                need = self._needed_w2_coord(j, cand_a, alpha_dq, chi, margin)
                return float(cand_a[np.argmin(need)]), 1.0
            dist = np.where(ok, (cand_a - xa) ** 2 + (cand_w - xw) ** 2, np.inf)
            i = int(np.argmin(dist))
            best = (float(cand_a[i]), float(cand_w[i]))
        return best


def _projection_kernels():
    """ppc_gym.envs._accounting (numba), or None where numba is missing."""
    try:
        from ppc_gym.envs import _accounting
    except ImportError:
        return None
    return _accounting


__all__ = ["GAINS", "GainSpace", "chi_at"]
