"""The blast puzzle game itself, without Gymnasium: :class:`BlastGame`.

A move is a tap ``a`` in ``0..1023`` on a 32 x 32 grid over the playfield (row ``a // 32``
from the top, column ``a % 32`` from the left, the tap at the centre of its cell). The tap
selects the item nearest to it if that item is a *target* (a bubble in a same-colour touching
group of >= 2, or a booster), otherwise the nearest target, as in the paper (Section 4.1:
"the closest available match or booster"). Every tap is one move.

One move: pop the group (or fire the booster, see :mod:`sbi_churn.env.effects`); a group of
>= 5 leaves a booster where it was tapped; crates touching a popped bubble lose a hit point,
balloons touching a popped bubble of their colour pop; boosters' blasts pop every bubble and
balloon they reach and hit every crate once. Every removed item respawns as a bubble on top of
its column, colour drawn from the level's spawn weights; the pile settles under gravity
(:mod:`sbi_churn.env.physics`). If then no target is left the bubbles' colours are reshuffled,
free. The level is passed when every goal is met within ``move_budget`` moves.

Randomness (spawn colours, spawn jitter, rocket directions, reshuffles) comes only from the
game's generator, seeded by ``seed``; the starting board comes from the level's own seed, so
every episode of a level starts on the same board.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sbi_churn.tables.errors import SbiChurnError

from . import effects as fx
from . import kernels
from .board import initial_board
from .levels import Level, load_level
from .physics import FIDELITIES, RADIUS, Pile

__all__ = [
    "N_ACTIONS",
    "BlastGame",
    "GameOverError",
    "GameSnapshot",
    "GoalDemand",
    "RewardWeights",
]

N_ACTIONS = 1024
GRID = 32

# The reductions' ufuncs, called directly: ndarray.sum/.max/.any go through a Python wrapper
# (numpy's _methods) that costs about as much as the reduction itself on a board's ~80 items.
_add, _max, _any = np.add.reduce, np.maximum.reduce, np.logical_or.reduce


class GameOverError(SbiChurnError, RuntimeError):
    """A move was asked of a game that has ended; start a new one (or ``reset``)."""


@dataclass(frozen=True)
class GoalDemand:
    """The goals' remaining demand (:meth:`BlastGame.goal_demand`).

    ``bubbles_by_color``: ``(n_colors,)`` bubbles still wanted of each of the level's colours;
    ``crates`` / ``balloons``: whether a crate or balloon goal is still open.
    """

    bubbles_by_color: np.ndarray
    crates: bool
    balloons: bool


@dataclass(frozen=True)
class RewardWeights:
    """The paper's reward terms (Section 4.1), one weight each.

    Per move: ``move`` (a small penalty), ``goal_progress`` times the share of the level's goal
    units this move cleared (so a whole level is worth at most ``goal_progress``),
    ``obstacle`` per crate hit or balloon popped; at the end ``win`` plus ``win_moves_left``
    times the share of the budget left, or ``lose``.
    """

    move: float = -0.01
    goal_progress: float = 1.0
    obstacle: float = 0.02
    win: float = 1.0
    win_moves_left: float = 0.5
    lose: float = -1.0


@dataclass(frozen=True, slots=True)
class GameSnapshot:
    """Everything that determines a game's future given its generator: picklable arrays.

    ``pos`` ``(n, 2)`` px; ``kind``, ``color``, ``hp``, ``aux`` ``(n,)`` int8 (see
    :mod:`~sbi_churn.env.effects`); ``progress`` ``(n_goals,)`` uncapped goal units done;
    ``rng_state`` the generator's ``bit_generator.state``. ``derived``: what the game had
    already computed from these arrays (touching pairs, group labels, target mask, tap items;
    any may be None), so a restore does not compute it again; read-only, never part of the
    state's meaning.
    """

    pos: np.ndarray
    kind: np.ndarray
    color: np.ndarray
    hp: np.ndarray
    aux: np.ndarray
    progress: np.ndarray
    moves_used: int
    passed: bool
    done: bool
    rng_state: dict
    derived: tuple | None = None


class BlastGame:
    """One play of one level. See the module docstring for the rules.

    Parameters
    ----------
    level: a :class:`Level`, a level dict or a path to a level JSON file.
    seed: seeds the game's generator (spawns, rocket directions, reshuffles).
    move_budget: moves allowed; default the level's human ``move_limit``.
    fidelity: ``"full"`` or ``"planning"`` physics (:data:`~sbi_churn.env.physics.FIDELITIES`);
        may be changed between moves.
    reward_weights: the reward terms.
    """

    def __init__(
        self,
        level,
        seed: int,
        move_budget: int | None = None,
        fidelity: str = "full",
        reward_weights: RewardWeights | None = None,
    ) -> None:
        self.level: Level = load_level(level)
        if fidelity not in FIDELITIES:
            raise ValueError(f"fidelity is {fidelity!r}; expected one of {list(FIDELITIES)}")
        self.fidelity = fidelity
        self.move_budget = int(self.level.move_limit if move_budget is None else move_budget)
        if self.move_budget < 1:
            raise ValueError(f"move_budget is {self.move_budget}; expected >= 1")
        self.reward_weights = reward_weights or RewardWeights()
        lv = self.level
        self.width = lv.columns * 2 * RADIUS + 0.5 * RADIUS
        self.height = lv.rows * 2 * RADIUS
        self._start = initial_board(lv, self.width, self.height)
        self.n_items = len(self._start[1])
        # Crates and balloons are only ever placed by the level (a respawn makes a bubble).
        self._has_obstacles = bool(np.isin(self._start[1], (fx.CRATE, fx.BALLOON)).any())
        self.pile = Pile(self.n_items, self.width, self.height)
        cols = (np.arange(N_ACTIONS) % GRID + 0.5) * self.width / GRID
        rows = self.height - (np.arange(N_ACTIONS) // GRID + 0.5) * self.height / GRID
        self.tap_points = np.stack([cols, rows], axis=1)  # (1024, 2) px
        self._tap_points_x2 = -2.0 * self.tap_points
        self._tap_xy = self.tap_points.tolist()  # (x, y) floats per tap, for one-tap lookups
        self._cell_constants = self._tiled_cell_constants(self.n_items)
        self._item_index = np.arange(self.n_items)
        self._weights_cdf = np.cumsum(lv.spawn_weights) / sum(lv.spawn_weights)
        self._goal_color = np.array(
            [lv.colors.index(g.color) if g.type == "color" else -1 for g in lv.goals]
        )
        self._goal_type = [g.type for g in lv.goals]
        self._goal_count = np.array([g.count for g in lv.goals])
        self._goal_count_list = [int(g.count) for g in lv.goals]
        self._demand: tuple | None = None  # (progress, GoalDemand) last computed
        self._n_colors = len(lv.colors)
        self.goals_required = int(self._goal_count.sum())
        self.reset(seed)

    # ----------------------------------------------------------------- state
    def reset(self, seed: int) -> None:
        """Start a new play of the level on its starting board, generator seeded by ``seed``."""
        pos, kind, color, hp = self._start
        self.pos, self.kind, self.color, self.hp = pos.copy(), kind.copy(), color.copy(), hp.copy()
        self.aux = np.zeros(self.n_items, dtype=np.int8)
        self.progress = np.zeros(len(self._goal_count), dtype=np.int64)
        self.moves_used = 0
        self.passed = False
        self.done = False
        self.rng = np.random.default_rng(seed)
        self._labels = self._targets = self._taps = self._sq = None
        self._unsettled = False  # set by step_outcome(): the board is mid-move

    def snapshot(self) -> GameSnapshot:
        """The game's state as a :class:`GameSnapshot` (a few µs: array copies)."""
        if self._unsettled:
            raise GameOverError("this game was left mid-move by step_outcome(); no snapshot")
        return GameSnapshot(
            self.pos.copy(),
            self.kind.copy(),
            self.color.copy(),
            self.hp.copy(),
            self.aux.copy(),
            self.progress.copy(),
            self.moves_used,
            self.passed,
            self.done,
            self.rng.bit_generator.state,
            self._derived(),
        )

    def _derived(self) -> tuple | None:
        """The cached ``(pairs, labels, targets, taps)`` of the current state, read-only
        (shared between the game and its snapshots, so they must never be written)."""
        if self._labels is None:
            return None
        for a in (self._pairs, self._labels, self._targets, self._taps):
            if a is not None:
                a.setflags(write=False)
        return (self._pairs, self._labels, self._targets, self._taps)

    def restore(
        self, snapshot: GameSnapshot, seed: int | None = None, *, reseed: int | None = None
    ) -> None:
        """Bring the game back to ``snapshot``. With ``seed`` (alias ``reseed``) not None the
        generator is reseeded instead of restored, so a planner simulating from a snapshot
        never sees the real game's future draws. Restoring the same snapshot (and seed) and
        playing the same taps gives bit-identical results, and so does the original game."""
        s = snapshot
        self.pos, self.kind, self.color = s.pos.copy(), s.kind.copy(), s.color.copy()
        self.hp, self.aux, self.progress = s.hp.copy(), s.aux.copy(), s.progress.copy()
        self.moves_used, self.passed, self.done = s.moves_used, s.passed, s.done
        seed = reseed if seed is None else seed
        if seed is None:
            self.rng.bit_generator.state = s.rng_state
        else:
            self.rng = np.random.default_rng(seed)
        self._labels = self._targets = self._taps = self._sq = None
        self._unsettled = False
        derived = getattr(s, "derived", None)  # absent from snapshots pickled before it existed
        if derived is not None:
            self._pairs, self._labels, self._targets, self._taps = derived

    @property
    def goals_cleared(self) -> int:
        """Goal units done, each goal capped at its count (Python ints over a level's handful
        of goals: cheaper than numpy calls)."""
        return sum(map(min, self.progress.tolist(), self._goal_count_list))

    @property
    def goal_counts(self) -> np.ndarray:
        """Goal units required per goal, ``(n_goals,)``."""
        return self._goal_count

    @property
    def goals_left(self) -> np.ndarray:
        """Goal units still to do per goal, ``(n_goals,)``."""
        return np.maximum(self._goal_count - self.progress, 0)

    @property
    def moves_left(self) -> int:
        return self.move_budget - self.moves_used

    @property
    def touching_pairs(self) -> np.ndarray:
        """``(k, 2)`` index pairs of items in contact on the current board (read-only)."""
        self.group_labels()
        if self._pairs is None:
            self._pairs = fx.touching_pairs(self.pos)
            self._pairs.setflags(write=False)
        return self._pairs

    def goal_demand(self) -> GoalDemand:
        """What the goals still need, as a policy sees it on the goal panel (read-only; the
        same object while the goals' progress stays the same)."""
        done = tuple(self.progress.tolist())
        cached = self._demand
        if cached is not None and cached[0] == done:
            return cached[1]
        left = [max(c - d, 0) for c, d in zip(self._goal_count_list, done, strict=True)]
        colors = np.zeros(len(self.level.colors), dtype=np.int64)
        for c, gtype, n in zip(self._goal_color.tolist(), self._goal_type, left, strict=True):
            if gtype == "color":
                colors[c] += n
        colors.setflags(write=False)
        wanted = {t for t, n in zip(self._goal_type, left, strict=True) if n > 0}
        demand = GoalDemand(colors, "crate" in wanted, "balloon" in wanted)
        self._demand = (done, demand)
        return demand

    def run_record(self) -> dict:
        """What a Runs-table row needs from this play."""
        return {
            "passed": bool(self.passed),
            "moves_used": int(self.moves_used),
            "move_budget": int(self.move_budget),
            "goals_required": self.goals_required,
            "goals_cleared": self.goals_cleared,
        }

    # ----------------------------------------------------------------- targets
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

    # ----------------------------------------------------------------- a move
    def step(self, action: int) -> tuple[float, bool, dict]:
        """Play one move (a tap ``0..1023``); return ``(reward, done, info)``."""
        reward, info, remove = self._move(action)
        self._respawn(remove)
        self.pos = self.pile.settle(self.pos, FIDELITIES[self.fidelity])
        info["settle_steps"] = self.pile.steps_taken
        self._labels = None
        info["reshuffles"] = self._reshuffle_until_playable()
        info.update(self.run_record())
        return reward, self.done, info

    def step_outcome(self, action: int) -> tuple[float, bool]:
        """``(reward, done)`` of the move ``action``, as :meth:`step` gives them, without the
        board after the move: no respawn, no physics, no reshuffle (a move's reward and end
        are decided by what it pops, before the pile settles). The board is left mid-move,
        so the game takes no further move until :meth:`restore` or :meth:`reset`. For a
        planner's last rollout move, whose resulting state nothing reads: it saves the
        move's physics, most of its cost."""
        reward, _, _ = self._move(action)
        self._labels = None
        self._unsettled = True
        return reward, self.done

    def _move(self, action: int) -> tuple[float, dict, np.ndarray]:
        """Everything a move decides before the pile settles: pops, blasts, crate hits, the
        booster made, goal progress, the move count, reward and end. Returns ``(reward, info,
        remove)``, ``remove`` the ``(n,)`` mask of items to respawn. ``info`` has its keys in
        :meth:`step`'s order, with ``settle_steps`` and ``reshuffles`` still 0."""
        if self.done:
            raise GameOverError("this game has ended; call reset(seed) before another move")
        if self._unsettled:
            raise GameOverError(
                "this game was left mid-move by step_outcome(); restore a snapshot first"
            )
        action = int(action)
        if not 0 <= action < N_ACTIONS:
            raise ValueError(f"action is {action}; expected a tap in 0..{N_ACTIONS - 1}")
        self._reshuffle_until_playable()  # no-op (no draw) on a playable board
        t, snapped = self.resolve_tap(action)
        kind, color, pos = self.kind, self.color, self.pos
        made, fired = None, 0
        crate_hit = None  # None: no crate was hit (the level may have none at all)
        if kind[t] == fx.BUBBLE:
            labels = self.group_labels()  # cached: resolve_tap computed them
            popped_balloons = None
            if not self._has_obstacles:  # balloons and crates never spawn: a level without them
                popped_bubbles = labels == labels[t]
                removed = popped_bubbles
            elif kernels.AVAILABLE:
                popped_bubbles, popped_balloons, crate_hit = kernels.pop_group(
                    pos, kind, color, labels, t
                )
                removed = popped_bubbles | popped_balloons
            else:
                popped_bubbles = labels == labels[t]
                near = fx.touching(pos, popped_bubbles)  # a group's members touch each other
                popped_balloons = near & (kind == fx.BALLOON) & (color == color[t])
                crate_hit = near & (kind == fx.CRATE)
                removed = popped_bubbles | popped_balloons
            made = fx.booster_for(np.count_nonzero(popped_bubbles))
        else:
            hit, fired = fx.blast(pos, kind, color, self.aux, self.touching_pairs, t)
            popped_bubbles = hit & (kind == fx.BUBBLE)
            popped_balloons = hit & (kind == fx.BALLOON)
            crate_hit = hit & (kind == fx.CRATE)
            # Bubbles, balloons and the fired boosters; a crate goes only when broken below.
            removed = hit & (kind != fx.CRATE)
        n_balloons = 0 if popped_balloons is None else np.count_nonzero(popped_balloons)
        if crate_hit is None:
            n_hit = n_broken = 0
            remove = removed.copy()  # the caller's to change; ``removed`` may be the group
        else:
            hp = self.hp
            hp[crate_hit] -= 1
            broken = crate_hit & (hp <= 0)
            remove = removed | broken
            n_hit, n_broken = np.count_nonzero(crate_hit), np.count_nonzero(broken)
        progress = self.progress
        before = self.goals_cleared
        by_color = None
        for g, gtype in enumerate(self._goal_type):
            if gtype == "color":
                if by_color is None:
                    by_color = np.bincount(color[popped_bubbles], minlength=self._n_colors)
                progress[g] += by_color[self._goal_color[g]]
            elif gtype == "crate":
                progress[g] += n_broken
            else:
                progress[g] += n_balloons
        info = {
            "popped": np.count_nonzero(popped_bubbles),
            "balloons_popped": n_balloons,
            "crates_hit": n_hit,
            "crates_broken": n_broken,
            "boosters_fired": fired,
            "booster_made": None,
            "snapped": snapped,
            "target_kind": fx.KIND_NAMES[kind[t]],
        }
        if made is not None:
            remove[t] = False
            kind[t], self.aux[t] = made, self.rng.integers(2)
            info["booster_made"] = fx.KIND_NAMES[made]
        info["settle_steps"] = info["reshuffles"] = 0  # set by step(), after the settle
        self.moves_used += 1
        after = self.goals_cleared
        cleared = after - before
        w = self.reward_weights
        reward = w.move + w.goal_progress * cleared / self.goals_required
        reward += w.obstacle * (info["crates_hit"] + info["balloons_popped"])
        if cleared or info["crates_hit"] or info["balloons_popped"]:
            self.passed = after == self.goals_required  # every goal met (each capped at its count)
        if self.passed:
            reward += w.win + w.win_moves_left * self.moves_left / self.move_budget
            self.done = True
        elif self.moves_used >= self.move_budget:
            reward += w.lose
            self.done = True
        info["goal_progress"] = cleared
        return float(reward), info, remove

    def _respawn(self, remove: np.ndarray) -> None:
        """Turn the removed items (mask ``remove`` ``(n,)``) into new bubbles stacked on top of
        their columns."""
        slots = remove.nonzero()[0]
        k = len(slots)
        if k == 0:
            return
        rng, pos = self.rng, self.pos
        colors = self._weights_cdf.searchsorted(rng.random(k), "right")
        jitter = rng.uniform(-0.15 * RADIUS, 0.15 * RADIUS, k)
        # Highest staying item within 1.8 R of each new column, then stack the new items in
        # order on top of it and of each other (the same maxima a one-by-one scan finds).
        reach = 1.8 * RADIUS
        if kernels.AVAILABLE:
            kernels.respawn(
                pos,
                self.kind,
                self.color,
                self.hp,
                self.aux,
                remove,
                colors,
                jitter,
                self.width,
                reach,
            )
            return
        self.color[slots] = colors
        self.kind[slots], self.hp[slots], self.aux[slots] = fx.BUBBLE, 0, 0
        stay = pos[~remove]
        old = pos[slots]
        by_height = old[:, 1].argsort(kind="stable")
        order = slots[by_height]
        xs = np.minimum(np.maximum(old[by_height, 0] + jitter, RADIUS), self.width - RADIUS)
        window = np.abs(stay[:, 0] - xs[:, None]) < reach
        tops = _max(np.where(window, stay[:, 1], -np.inf), axis=1, initial=-np.inf)
        placed: list[tuple[float, float]] = []
        for x, top in zip(xs.tolist(), tops.tolist(), strict=True):
            for px, py in placed:
                if py > top and abs(px - x) < reach:
                    top = py
            if top == -np.inf:
                top = -RADIUS
            placed.append((x, top + 2 * RADIUS + 0.5))
        pos[order] = placed

    def _reshuffle_until_playable(self) -> int:
        """Shuffle bubble colours (no move spent) until a target exists; return how many times."""
        shuffles = 0
        while not _any(self.target_mask()):
            bubbles = np.flatnonzero(self.kind == fx.BUBBLE)
            shuffles += 1
            if shuffles <= 20:
                self.color[bubbles] = self.color[self.rng.permutation(bubbles)]
            else:  # a board no shuffle fixes: paint a bubble's nearest bubble its colour
                i = bubbles[0]
                d2 = ((self.pos[bubbles] - self.pos[i]) ** 2).sum(-1)
                d2[0] = np.inf
                self.color[bubbles[int(d2.argmin())]] = self.color[i]
            self._labels = None
        return shuffles
