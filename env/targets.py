"""What a tap acts on: the tap grid, the targets and the legal taps of a :class:`BlastGame`.

A move is a tap ``a`` in ``0..1023`` on a 32 x 32 grid over the playfield (row ``a // 32``
from the top, column ``a % 32`` from the left, the tap at the centre of its cell). The tap
selects the item nearest to it if that item is a *target* (a bubble in a same-colour touching
group of >= 2, or a booster), otherwise the nearest target, as in the paper (Section 4.1:
"the closest available match or booster").

:class:`TapTargets` is the part of :class:`~sbi_churn.env.game.BlastGame` that answers these
questions about the current board: touching groups, the target mask, the item each tap acts on,
the action mask, one canonical legal tap per target, and a planner's weighted draw of a valid
tap. It reads the game's board (``pos``, ``kind``, ``color``) and keeps its answers in the
game's per-state caches (``_pairs``, ``_labels``, ``_targets``, ``_taps``, ``_sq``), which a
change of the board resets (``_labels = None``). Compiled kernels (:mod:`sbi_churn.env.kernels`)
do the work where numba is installed; the numpy code here is the reference and the fallback.
"""

from __future__ import annotations

import numpy as np

from . import effects as fx
from . import kernels

__all__ = ["GRID", "N_ACTIONS", "TapTargets"]

N_ACTIONS = 1024
GRID = 32

# The reductions' ufuncs, called directly: ndarray.sum/.any go through a Python wrapper (numpy's
# _methods) that costs about as much as the reduction itself on a board's ~80 items.
_add, _any = np.add.reduce, np.logical_or.reduce


class TapTargets:
    """The tap geometry and targets of a :class:`~sbi_churn.env.game.BlastGame` (a base class
    of it; see the module docstring for what it reads and caches)."""

    def _init_taps(self) -> None:
        """The tap grid of this level's playfield (``width`` x ``height`` px, ``n_items``)."""
        cols = (np.arange(N_ACTIONS) % GRID + 0.5) * self.width / GRID
        rows = self.height - (np.arange(N_ACTIONS) // GRID + 0.5) * self.height / GRID
        self.tap_points = np.stack([cols, rows], axis=1)  # (1024, 2) px
        self._tap_points_x2 = -2.0 * self.tap_points
        self._tap_xy = self.tap_points.tolist()  # (x, y) floats per tap, for one-tap lookups
        self._cell_constants = self._tiled_cell_constants(self.n_items)
        self._item_index = np.arange(self.n_items)

    @property
    def touching_pairs(self) -> np.ndarray:
        """``(k, 2)`` index pairs of items in contact on the current board (read-only)."""
        self.group_labels()
        if self._pairs is None:
            self._pairs = fx.touching_pairs(self.pos)
            self._pairs.setflags(write=False)
        return self._pairs

    def group_labels(self) -> np.ndarray:
        """Per item ``(n,)``: its touching group's label (>= 0) or -1 (cached per state)."""
        if self._labels is None:
            self._pairs = None  # measured when a move or a policy needs them
            self._labels = fx.group_labels(self.pos, self.kind, self.color)
            self._taps = self._targets = self._sq = None
        return self._labels

    def tap_items(self) -> np.ndarray:
        """The item nearest to each tap point ``(1024,)`` (cached per state)."""
        self.group_labels()
        if self._taps is None:
            self._taps = self._nearest(self._tap_points_x2)
        return self._taps

    def tap_item(self, action: int) -> int:
        """The item nearest to tap ``action``: ``tap_items()[action]``, without computing the
        other 1 023 taps when they are not cached (a planner's sampler checks one tap). The
        one-row product may round differently from the full one in the last bit, so the two
        can differ only where two items are equally near to within ~1e-12 px^2."""
        if self._labels is not None and self._taps is not None:
            return int(self._taps[action])
        score = self._tap_points_x2[action] @ self.pos.T
        score += self._item_sq()
        return int(score.argmin())

    def draw_target_tap(self, cdf: np.ndarray, rng: np.random.Generator, max_draws: int) -> int:
        """A tap drawn with probabilities ``diff(cdf)`` (``cdf`` ``(1024,)`` the unnormalised
        cumulative weights), redrawn until the item nearest to it is a target, at most
        ``max_draws`` times; -1 if no draw was (a planner's rejection sampler: accepted taps
        follow the weights restricted to the targets' taps). One ``rng.random()`` a draw;
        nearest as :meth:`resolve_tap` measures it. Compiled where numba is installed."""
        targets = self.target_mask()
        if kernels.AVAILABLE:
            return int(
                kernels.draw_target_tap(cdf, targets, self.tap_points, self.pos, rng, max_draws)
            )
        last = len(cdf) - 1
        total = cdf[-1]
        # A peaked policy redraws the same few taps: each tap's verdict is looked up once.
        verdict: dict[int, bool] = {}
        for _ in range(max_draws):
            tap = min(int(cdf.searchsorted(rng.random() * total, side="right")), last)
            valid = verdict.get(tap)
            if valid is None:
                valid = verdict[tap] = bool(targets[self._tap_d2(tap).argmin()])
            if valid:
                return tap
        return -1

    def _nearest(self, points_x2: np.ndarray) -> np.ndarray:
        """Nearest item to each point, given ``-2 * points`` ``(m, 2)``: argmin of
        ``|p|^2 - 2 t.p`` by one small matrix product (3x faster than a k-d tree here)."""
        score = points_x2 @ self.pos.T
        score += self._item_sq()
        return score.argmin(axis=1)

    def _item_sq(self) -> np.ndarray:
        """``|p|^2`` of each item ``(n,)``, cached with the state's group labels (a planner's
        sampler asks for many taps of one state)."""
        sq = self._sq
        if sq is None or self._labels is None:
            sq = _add(self.pos * self.pos, axis=1)
            self._sq = sq if self._labels is not None else None
        return sq

    def target_mask(self) -> np.ndarray:
        """Items a tap can act on ``(n,)``: bubbles in a group of >= 2, and boosters."""
        if self._labels is None or self._targets is None:
            self._targets = (self.group_labels() >= 0) | (self.kind >= fx.ROCKET)
        return self._targets

    def action_mask(self) -> np.ndarray:
        """``(1024,)`` bool: taps whose nearest item is a target (a valid group or booster)."""
        return self.target_mask()[self.tap_items()]

    def legal_actions(self) -> np.ndarray:
        """One canonical tap per distinct group or booster, ascending ``int64``.

        The tap is the cell holding the centre of the target's lowest-index item whose cell
        maps back to that target, so the tap is also ``action_mask()``-true. A target with no
        such cell (all of it above the top of the playfield, in a loose pile) gets a cell of
        its own that snaps to it, if one exists; so there is a legal action whenever there
        is a target."""
        return self.legal_targets()[0]

    def legal_targets(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`legal_actions` and, for each, the item ``(m,)`` its tap acts on."""
        labels = self.group_labels()
        targets = self.target_mask()
        if kernels.AVAILABLE:
            target, key, cells = kernels.legal_candidates(
                self.pos, labels, self.kind, self.width, self.height
            )
            hit = self._nearest(self._tap_points_x2[cells])
            cells_ok, hit_ok, missing = kernels.first_valid_taps(labels, targets, key, cells, hit)
        else:
            target, key, cells, hit, cells_ok, hit_ok, missing = self._valid_taps_numpy(
                labels, targets
            )
        if _any(missing):  # taps that miss every target snap to the nearest target
            d = self._tap_points_x2[cells[missing]] @ self.pos[target].T
            d += (self.pos[target] ** 2).sum(1)
            snapped = target[d.argmin(axis=1)]
            snap_key = np.where(labels[snapped] >= 0, labels[snapped], snapped)
            mine = snap_key == key[missing]
            _, extra = np.unique(key[missing][mine], return_index=True)
            cells_ok = np.concatenate([cells_ok, cells[missing][mine][extra]])
            hit_ok = np.concatenate([hit_ok, snapped[mine][extra]])
        if len(cells_ok) == 0 and len(target):  # every target's own cell hits another one
            cell = int(cells[0])
            cells_ok, hit_ok = np.array([cell]), np.array([self.resolve_tap(cell)[0]])
        order = cells_ok.argsort()
        return cells_ok[order], hit_ok[order]

    def _valid_taps_numpy(self, labels: np.ndarray, targets: np.ndarray) -> tuple:
        """:func:`~sbi_churn.env.kernels.legal_candidates` and
        :func:`~sbi_churn.env.kernels.first_valid_taps` in numpy (the reference, and the
        path without numba): ``(target, key, cells, hit, cells_ok, hit_ok, missing)``."""
        target = targets.nonzero()[0]
        owner = np.where(labels >= 0, labels, self._item_index)  # group label or booster id
        key = owner[target]
        cells = self._cell_of(self.pos[target])
        hit = self._nearest(self._tap_points_x2[cells])
        ok = owner[hit] == key
        # The first ok target of each key (targets come in item order): np.unique's
        # return_index without its Python wrapper.
        ok_at = ok.nonzero()[0]
        by_key = ok_at[key[ok_at].argsort(kind="stable")]
        sorted_keys = key[by_key]
        new_key = np.empty(len(by_key), dtype=bool)
        new_key[:1] = True
        np.not_equal(sorted_keys[1:], sorted_keys[:-1], out=new_key[1:])
        first = by_key[new_key]
        keys, cells_ok, hit_ok = key[first], cells[first], hit[first]
        missing = ~ok & ~targets[hit]
        if _any(missing):
            covered = np.zeros(self.n_items, dtype=bool)
            covered[keys] = True
            missing &= ~covered[key]
        return target, key, cells, hit, cells_ok, hit_ok, missing

    def _cell_of(self, points: np.ndarray) -> np.ndarray:
        """Grid cell ``(m,)`` of each point ``(m, 2)`` px: column ``x / width * 32``, row
        ``(height - y) / height * 32``, both clamped to the grid, computed on the flat
        ``(x, y, x, y, ...)`` values (the same operations per element, so the same cells;
        numpy's per-call cost is lower on a flat array than on a broadcast ``(m, 2)``)."""
        m2 = points.size
        if m2 > self._cell_constants[0].size:  # more points than items: tile further
            self._cell_constants = self._tiled_cell_constants(m2 // 2)
        sign, offset, extent = self._cell_constants
        flipped = points.reshape(-1) * sign[:m2]
        flipped += offset[:m2]  # (x, height - y)
        flipped /= extent[:m2]
        flipped *= GRID
        rc = flipped.astype(np.int64)
        # minimum/maximum: np.clip's Python overhead is most of its cost on 80 values.
        np.minimum(np.maximum(rc, 0, out=rc), GRID - 1, out=rc)
        return rc[1::2] * GRID + rc[::2]

    def _tiled_cell_constants(self, points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``_cell_of``'s per-value sign, offset and extent for ``points`` points, flat."""
        return (
            np.tile([1.0, -1.0], points),
            np.tile([0.0, self.height], points),
            np.tile([self.width, self.height], points),
        )

    def resolve_tap(self, action: int) -> tuple[int, bool]:
        """The item a tap acts on, and whether the tap missed (snapped to the nearest target)."""
        targets = self.target_mask()
        tx, ty = self._tap_xy[action]
        if kernels.AVAILABLE:
            return kernels.resolve_tap(self.pos, targets, tx, ty)
        d2 = self._tap_d2(action)
        nearest = int(d2.argmin())
        if targets[nearest]:
            return nearest, False
        return int(np.where(targets, d2, np.inf).argmin()), True

    def _tap_d2(self, action: int) -> np.ndarray:
        """Squared distance ``(n,)`` of every item to tap ``action``'s point (bit for bit the
        sum of squares over the last axis; the kernels compute the same)."""
        tx, ty = self._tap_xy[action]
        dx = self.pos[:, 0] - tx
        dy = self.pos[:, 1] - ty
        return dx * dx + dy * dy
