"""Monte Carlo tree search for the blast game: the paper's four variants as one search.

The paper (Sections 2.3 and 5.1) iterates select / expand / simulate / backpropagate:

* **Select**: from the root, follow ``argmax V(child)/N(child) + c sqrt(ln N(node) / N(child))``
  (UCT, Eq. 1, ``c = sqrt(2)``) while every legal action of the node has a child.
* **Expand**: take one untried legal action (in a random order) and add the resulting state.
* **Simulate**: play at most ``rollout_moves`` (10) moves from the new state with the rollout
  policy and score the return ``sum_t gamma^t r_t``.
* **Backpropagate**: ``N(s_d) += 1``, ``G(s_d) = r_d + gamma G(s_{d+1})``, ``V(s_d) += G(s_d)``,
  from the new node up to the root, where ``r_d`` is the reward of the move into ``s_d``.

Two switches give the paper's variants (Section 5.1.1): ``rollout_policy`` is ``"uniform"``
(a random legal group) or ``"drl"`` (sampled from the PPO policy), and ``gamma`` is 1 (vanilla)
or 0.9 (myopic, in the rollout return and in backpropagation alike)::

    mcts-vanilla     uniform, gamma 1      mcts-drl          drl, gamma 1
    mcts-myopic      uniform, gamma 0.9    mcts-drl-myopic   drl, gamma 0.9

The planner treats the game as deterministic (the paper's assumption), which allows reusing
the subtree below the chosen action at the next decision. It never sees the real game's future
random draws: it simulates on its own game object (``sim``, possibly at a cheaper fidelity),
restoring the real game's snapshot with a spawn seed drawn from the planner's own generator.

The tree is a struct of arrays in the spirit of mctx: one row per node, statistics in numpy
arrays, children as a per-node array aligned with the node's legal actions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

__all__ = ["MCTS", "VARIANTS", "MCTSConfig", "Tree", "uniform_rollout_policy"]

RolloutPolicy = Callable[[Any, np.random.Generator], int]


@dataclass(frozen=True)
class MCTSConfig:
    """Search parameters; defaults are the paper's (Sections 2.3, 5.1.2)."""

    iterations: int = 200  # Sec. 5.1.2: 200 iterations per decision
    rollout_moves: int = 10  # Sec. 5.1.2: at most 10 rollout moves per simulation
    exploration: float = math.sqrt(2)  # Sec. 2.3, Eq. 1: UCT constant c
    gamma: float = 1.0  # Sec. 5.1.1: 1 vanilla, 0.9 myopic (rollout and backpropagation)
    rollout_policy: Literal["uniform", "drl"] = "uniform"  # Sec. 5.1.1: "drl" samples PPO
    reuse_subtree: bool = True  # Sec. 5.1.2: keep the subtree below the chosen action
    # Ours: scale mean returns to [0, 1] by the smallest and largest return seen in the tree
    # (as MuZero does), so c = sqrt(2) keeps its meaning whatever the reward weights' scale.
    normalise_values: bool = True


#: The paper's four variants (Section 5.1.1), by Runs-table agent name.
VARIANTS: dict[str, MCTSConfig] = {
    "mcts-vanilla": MCTSConfig(gamma=1.0, rollout_policy="uniform"),
    "mcts-drl": MCTSConfig(gamma=1.0, rollout_policy="drl"),
    "mcts-myopic": MCTSConfig(gamma=0.9, rollout_policy="uniform"),
    "mcts-drl-myopic": MCTSConfig(gamma=0.9, rollout_policy="drl"),
}


def uniform_rollout_policy(game: Any, rng: np.random.Generator) -> int:
    """A uniformly random legal action (one per distinct group or booster)."""
    legal = game.legal_actions()
    return int(legal[rng.integers(legal.size)])


class Tree:
    """A search tree as arrays, one row per node (node 0 is the root).

    Attributes
    ----------
    parent : (n,) int64
        Parent node, -1 for the root.
    action : (n,) int64
        Tap that led from the parent to the node (-1 for the root).
    visits : (n,) int64
        ``N(s)``: simulations through the node.
    value_sum : (n,) float64
        ``V(s)``: sum of the returns ``G(s)`` backpropagated through the node.
    reward : (n,) float64
        ``r``: reward of the move into the node (0 for the root).
    terminal : (n,) bool
        Whether the game was over in the node's state.
    snapshot : list
        The game snapshot of each node's state.
    legal : list of (k,) int64 arrays
        Each node's legal actions, in the (random) order they are expanded.
    children : list of (k,) int64 arrays
        Child node per legal action, -1 while unexpanded; the first ``n_expanded`` are set.
    """

    def __init__(self, capacity: int = 256) -> None:
        self.n = 0
        self.parent = np.zeros(capacity, dtype=np.int64)
        self.action = np.zeros(capacity, dtype=np.int64)
        self.visits = np.zeros(capacity, dtype=np.int64)
        self.value_sum = np.zeros(capacity, dtype=np.float64)
        self.reward = np.zeros(capacity, dtype=np.float64)
        self.terminal = np.zeros(capacity, dtype=bool)
        self.n_expanded = np.zeros(capacity, dtype=np.int64)
        self.return_range = [math.inf, -math.inf]  # smallest and largest G backpropagated
        self.snapshot: list[Any] = []
        self.legal: list[np.ndarray] = []
        self.children: list[np.ndarray] = []

    def add(
        self,
        parent: int,
        action: int,
        reward: float,
        terminal: bool,
        snapshot: Any,
        legal: np.ndarray,
    ) -> int:
        """Append a node and return its index (the arrays grow by doubling)."""
        if self.n == self.parent.size:
            for name in (
                "parent",
                "action",
                "visits",
                "value_sum",
                "reward",
                "terminal",
                "n_expanded",
            ):
                old = getattr(self, name)
                setattr(self, name, np.concatenate([old, np.zeros_like(old)]))
        i = self.n
        self.parent[i], self.action[i], self.reward[i], self.terminal[i] = (
            parent,
            action,
            reward,
            terminal,
        )
        self.visits[i] = 0
        self.value_sum[i] = 0.0
        self.n_expanded[i] = 0
        self.snapshot.append(snapshot)
        self.legal.append(np.asarray(legal, dtype=np.int64))
        self.children.append(-np.ones(len(legal), dtype=np.int64))
        self.n += 1
        return i

    def expanded_children(self, node: int) -> np.ndarray:
        return self.children[node][: self.n_expanded[node]]

    def subtree(self, node: int) -> Tree:
        """A new tree holding ``node`` and its descendants, re-indexed, statistics kept."""
        out = Tree(capacity=max(16, self.n))
        out.return_range = list(self.return_range)
        order = [node]
        new_index = {node: 0}
        for old in order:  # breadth first; ``order`` grows while we walk it
            new_parent = -1 if old == node else new_index[int(self.parent[old])]
            i = out.add(
                new_parent,
                int(self.action[old]),
                float(self.reward[old]),
                bool(self.terminal[old]),
                self.snapshot[old],
                self.legal[old].copy(),
            )
            out.visits[i], out.value_sum[i] = self.visits[old], self.value_sum[old]
            out.n_expanded[i] = self.n_expanded[old]
            for child in self.expanded_children(old):
                new_index[int(child)] = len(order)
                order.append(int(child))
        for old, i in new_index.items():
            kids = self.expanded_children(old)
            out.children[i][: kids.size] = [new_index[int(k)] for k in kids]
        out.parent[0], out.action[0], out.reward[0] = -1, -1, 0.0
        return out


class MCTS:
    """One planner for one game (one run).

    Parameters
    ----------
    sim:
        The planner's own game object, of the same level as the real game (any fidelity). Its
        state is overwritten freely; the real game is only read through ``snapshot()``.
    config:
        :class:`MCTSConfig`.
    rollout_policy:
        ``(game, rng) -> action``. Defaults to :func:`uniform_rollout_policy`; a DRL variant
        passes a PPO policy sampler (see :func:`sbi_churn.agents.players.drl_rollout_policy`).
    seed:
        Seeds the planner's generator: expansion order, rollout actions and spawn reseeds.
    """

    def __init__(
        self,
        sim: Any,
        config: MCTSConfig = MCTSConfig(),
        rollout_policy: RolloutPolicy | None = None,
        seed: int = 0,
    ) -> None:
        self.sim = sim
        self.config = config
        self.rollout_policy = rollout_policy or uniform_rollout_policy
        self.rng = np.random.default_rng(seed)
        self.tree: Tree | None = None

    # -- public -----------------------------------------------------------------------------
    def plan(self, game: Any) -> int:
        """Run ``config.iterations`` iterations from ``game``'s state; return the chosen tap.

        The choice is the most visited child of the root (ties: the higher mean return).
        """
        if self.tree is None:
            self.tree = Tree(capacity=self.config.iterations + 1)
            snap = game.snapshot()
            self.tree.add(-1, -1, 0.0, bool(game.done), snap, self._shuffled(game.legal_actions()))
        tree = self.tree
        for _ in range(self.config.iterations):
            self._iterate(tree)
        kids = tree.expanded_children(0)
        if kids.size == 0:
            legal = game.legal_actions()
            if legal.size == 0:
                raise RuntimeError("no legal action in the current state")
            return int(legal[0])
        visits = tree.visits[kids]
        means = tree.value_sum[kids] / np.maximum(visits, 1)
        best = kids[np.lexsort((-means, -visits))[0]]
        return int(tree.action[best])

    def advance(self, action: int, game: Any) -> None:
        """Move the root to the child of ``action`` after the real game made that move.

        With subtree reuse the child's subtree is kept with its statistics; the new root's
        state becomes the real game's state, and children whose tap is no longer legal there
        are dropped (the real spawns may differ from the planner's).
        """
        tree = self.tree
        self.tree = None
        if tree is None or not self.config.reuse_subtree or game.done:
            return
        kids = tree.expanded_children(0)
        match = kids[tree.action[kids] == action]
        if match.size == 0:
            return
        sub = tree.subtree(int(match[0]))
        legal_now = game.legal_actions()
        keep_mask = np.isin(sub.legal[0][: sub.n_expanded[0]], legal_now)
        kept_actions = sub.legal[0][: sub.n_expanded[0]][keep_mask]
        kept_children = sub.children[0][: sub.n_expanded[0]][keep_mask]
        fresh = self._shuffled(np.setdiff1d(legal_now, kept_actions))
        sub.legal[0] = np.concatenate([kept_actions, fresh]).astype(np.int64)
        sub.children[0] = np.concatenate([kept_children, -np.ones(fresh.size, dtype=np.int64)])
        sub.n_expanded[0] = kept_actions.size
        sub.snapshot[0] = game.snapshot()
        sub.terminal[0] = bool(game.done)
        # Dropped children stay unreachable rows of the array; they cost memory, not time.
        self.tree = sub

    # -- one iteration ----------------------------------------------------------------------
    def _iterate(self, tree: Tree) -> None:
        cfg = self.config
        node = 0
        while not tree.terminal[node]:  # select
            if tree.n_expanded[node] < tree.legal[node].size:
                node = self._expand(tree, node)
                ret = tree.reward[node]
                if not tree.terminal[node]:
                    ret += cfg.gamma * self._rollout()
                break
            if tree.legal[node].size == 0:
                ret = tree.reward[node]
                break
            node = self._uct_child(tree, node)
        else:
            ret = tree.reward[node]
        while node >= 0:  # backpropagate G(s_d) = r_d + gamma G(s_{d+1})
            tree.visits[node] += 1
            tree.value_sum[node] += ret
            tree.return_range = [min(tree.return_range[0], ret), max(tree.return_range[1], ret)]
            parent = int(tree.parent[node])
            if parent >= 0:
                ret = tree.reward[parent] + cfg.gamma * ret
            node = parent

    def _uct_child(self, tree: Tree, node: int) -> int:
        kids = tree.expanded_children(node)
        n = tree.visits[kids]
        q = tree.value_sum[kids] / n
        low, high = tree.return_range
        if self.config.normalise_values and high > low:
            q = (q - low) / (high - low)
        score = q + self.config.exploration * np.sqrt(math.log(tree.visits[node]) / n)
        return int(kids[np.argmax(score)])

    def _expand(self, tree: Tree, node: int) -> int:
        k = int(tree.n_expanded[node])
        action = int(tree.legal[node][k])
        # The planner's own spawn seed: the real game's future draws stay unseen.
        self.sim.restore(tree.snapshot[node], seed=int(self.rng.integers(2**31)))
        reward, done, _ = self.sim.step(action)
        legal = np.empty(0, dtype=np.int64) if done else self._shuffled(self.sim.legal_actions())
        child = tree.add(node, action, reward, done, self.sim.snapshot(), legal)
        tree.children[node][k] = child
        tree.n_expanded[node] = k + 1
        return child

    def _rollout(self) -> float:
        """Play at most ``rollout_moves`` moves on ``sim`` from its state; the discounted return.

        The last move needs only its reward: on a game with ``step_outcome`` (the blast game)
        it is played without settling the board after it (the next iteration restores a
        snapshot anyway), the same return for one move's physics less."""
        cfg = self.config
        sim = self.sim
        last_move = getattr(sim, "step_outcome", None)
        ret, discount = 0.0, 1.0
        for k in range(cfg.rollout_moves):
            # No legality check here: the game reshuffles a board without targets, and the
            # policies read the legal actions (or the mask) themselves; asking twice per move
            # cost a tenth of the rollout.
            if sim.done:
                break
            action = self.rollout_policy(sim, self.rng)
            if last_move is not None and k == cfg.rollout_moves - 1:
                reward, done = last_move(action)
            else:
                reward, done, _ = sim.step(action)
            ret += discount * reward
            discount *= cfg.gamma
            if done:
                break
        return ret

    def _shuffled(self, actions: np.ndarray) -> np.ndarray:
        actions = np.asarray(actions, dtype=np.int64).copy()
        self.rng.shuffle(actions)
        return actions
