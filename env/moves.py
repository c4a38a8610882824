"""What a move does in the blast puzzle: pops, blasts, goals, reward, respawns and reshuffles.

One move: pop the group (or fire the booster, see :mod:`sbi_churn.env.effects`); a group of
>= 5 leaves a booster where it was tapped; crates touching a popped bubble lose a hit point,
balloons touching a popped bubble of their colour pop; boosters' blasts pop every bubble and
balloon they reach and hit every crate once. Every removed item respawns as a bubble on top of
its column, colour drawn from the level's spawn weights; the pile settles under gravity
(:mod:`sbi_churn.env.physics`). If then no target is left the bubbles' colours are reshuffled,
free. Every tap is one move; the level is passed when every goal is met within
``move_budget`` moves.

:class:`MoveRules` is the part of :class:`~sbi_churn.env.game.BlastGame` that plays a move; it
changes the game's board, goals' progress, move count and end, and draws from the game's
generator only. :class:`RewardWeights` are the reward's terms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sbi_churn.tables.errors import SbiChurnError

from . import effects as fx
from . import kernels
from .physics import FIDELITIES, RADIUS
from .targets import N_ACTIONS

__all__ = ["GameOverError", "MoveRules", "RewardWeights"]

# The reductions' ufuncs, called directly (see :mod:`sbi_churn.env.targets`).
_max, _any = np.maximum.reduce, np.logical_or.reduce


class GameOverError(SbiChurnError, RuntimeError):
    """A move was asked of a game that has ended; start a new one (or ``reset``)."""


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


class MoveRules:
    """The moves of a :class:`~sbi_churn.env.game.BlastGame` (a base class of it; see the
    module docstring for the rules)."""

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
