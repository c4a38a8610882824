"""AI players: PPO with ICM curiosity, the MCTS variants, and the playtesting runner.

Modules, one job each (torch is imported only by the PPO modules):

- :mod:`.ppo` (with :mod:`.ppo_losses`, :mod:`.networks`, :mod:`.icm`, :mod:`.vec_env`,
  :mod:`.checkpoint`): PPO training, ``sbi-churn train-ppo``.
- :mod:`.mcts`: one search, the paper's four variants by two switches (rollout policy, gamma).
- :mod:`.players`: the Runs table's agents (``ppo``, ``mcts-*``, ``random``, ``greedy``), one
  run of one level from a seed.
- :mod:`.runner` (and :mod:`.ray_backend`): many runs, resumable, local pool or Ray,
  ``sbi-churn playtest``.
- :mod:`.table2`: the paper's Table 2, ``sbi-churn table2``.
- :mod:`.games`: the games the agents play, by name (the blast puzzle; tests add a toy game).
- :mod:`.human_like` and :mod:`.skill_curves`: the virtual-human benchmark's players, and the
  skill curves (pass probability against skill, per level) their play gives the cohort.
"""
