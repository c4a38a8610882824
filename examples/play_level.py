"""Play a ladder level with the mouse (needs the ``play`` extra: pygame).

Run: ``python examples/play_level.py [LEVEL] [--seed S] [--budget-multiplier M]``

Click a group of two or more touching bubbles of one colour to pop it, or a booster to fire
it. The window shows moves left and the goals; close it or press Esc to quit, R to restart.
``--frames N`` plays N random clicks by itself and exits (used by the tests, with
``SDL_VIDEODRIVER=dummy``).
"""

from __future__ import annotations

import argparse

import numpy as np
from sbi_churn.env import BlastPuzzleEnv
from sbi_churn.env.targets import GRID

from sbi_churn.tables.errors import require

SIZE = 600
HUD = 70


def tap_at(env: BlastPuzzleEnv, x: int, y: int) -> int | None:
    """The tap (0..1023) under window pixel (x, y), or None outside the playfield."""
    game = env.game
    scale = SIZE / max(game.width, game.height)
    ox, oy = (SIZE - game.width * scale) / 2, (SIZE - game.height * scale) / 2
    wx, wy = (x - ox) / scale, (y - HUD - oy) / scale  # world x, distance from the top
    if not (0 <= wx < game.width and 0 <= wy < game.height):
        return None
    return int(wy / game.height * GRID) * GRID + int(wx / game.width * GRID)


def hud_text(env: BlastPuzzleEnv) -> str:
    game = env.game
    goals = ", ".join(
        f"{left} {g.color if g.type == 'color' else g.type + 's'}"
        for g, left in zip(game.level.goals, game.goals_left, strict=True)
    )
    status = "PASSED!" if game.passed else "out of moves" if game.done else ""
    return f"{game.level.name}  moves left {game.moves_left}  to do: {goals}  {status}"


def main() -> None:
    parser = argparse.ArgumentParser(description="Play a blast puzzle level with the mouse.")
    parser.add_argument("level", nargs="?", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--budget-multiplier", type=float, default=1.0)
    parser.add_argument("--frames", type=int, default=None, help="auto-play N clicks and exit")
    args = parser.parse_args()
    pygame = require("pygame", "play", "Playing with the mouse")
    env = BlastPuzzleEnv(
        level=args.level,
        render_mode="rgb_array",
        render_size=SIZE,
        move_budget_multiplier=args.budget_multiplier,
    )
    env.reset(seed=args.seed)
    pygame.init()
    screen = pygame.display.set_mode((SIZE, SIZE + HUD))
    pygame.display.set_caption("sbi_churn blast puzzle")
    font = pygame.font.SysFont(None, 24)
    rng = np.random.default_rng(args.seed)
    clicks = 0
    running = True
    while running:
        for event in pygame.event.get():
            if event.type == pygame.QUIT or (
                event.type == pygame.KEYDOWN and event.key == pygame.K_ESCAPE
            ):
                running = False
            elif event.type == pygame.KEYDOWN and event.key == pygame.K_r:
                env.reset(seed=args.seed)
            elif event.type == pygame.MOUSEBUTTONDOWN and not env.game.done:
                tap = tap_at(env, *event.pos)
                if tap is not None:
                    env.step(tap)
        if args.frames is not None:  # self-play for tests: click a valid tap
            if clicks >= args.frames:
                running = False
            elif not env.game.done:
                env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
            clicks += 1
        screen.fill((16, 18, 24))
        board = env.render()
        screen.blit(pygame.surfarray.make_surface(board.swapaxes(0, 1)), (0, HUD))
        screen.blit(font.render(hud_text(env), True, (230, 230, 230)), (10, 24))
        pygame.display.flip()
        pygame.time.wait(15)
    pygame.quit()
    print(hud_text(env))


if __name__ == "__main__":
    main()
