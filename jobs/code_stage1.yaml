# The authors' released code's recipe (../shared/reference/mapper-code-notes.md), stage 1: the paper's first
# curriculum stage (20x20, 4 agents, 10 dynamic obstacles, goal range 7) trained the way that code trains.
# Beside jobs/stage1.yaml (the paper as written), which stays. Where the code and the paper differ, the comment
# says which this follows; every field not set here is the project's default (the paper's number).
#   mapper-pbt train jobs/code_stage1.yaml --run-id code1
#   mapper-pbt train jobs/code_stage1.yaml --set model.mask_blocked_moves=true      # the masked variant
#   mapper-pbt train jobs/code_stage2.yaml --init-from results/code1                # then stage 2
# What it was measured to do: docs/experiments/code_recipe/README.md.

env:
  world:
    non_cooperative_share: 0.6  # the code: 60 % of the dynamic obstacles are blind (the paper says 50 %)
    dynamic_patience: null      # the code's obstacles keep a goal until they reach it (the project's default
                                # 10 lets a stuck obstacle draw a new goal)
    # corner_cutting stays false (the code does not test corners; the project's world never allows it, and
    # model.mask_blocked_moves needs it off): a deviation from the code, listed in docs/deviations.md.
  guidance:
    mode: carrot                # the code: A* every step on the static map plus the agents and obstacles in
                                # view, the waypoint 3 path cells ahead (carrot_lookahead's default; the paper:
                                # A* on the static map once, waypoints every 5 cells)
  reward:
    preset: code                # the code's table: move -0.01, wait -0.02, static collision -5, agent and
                                # dynamic -0.25, oscillation -0.3 also when waiting, off-route factor 0.5
                                # against the per-step (carrot) path, goal +30

a2c:
  returns: monte_carlo          # the code: one update per agent per episode, discounted returns, no bootstrap
  recipe: paper                 # the code: raw advantages, reward scale 1, no gradient clipping
  value_coef: 0.001             # the code: loss = mean(-log pi A) + 0.001 mean(A^2) - 0.01 sum(H)
  entropy_reduction: episode_sum  # the code sums the entropy over the agent's episode (0.01 x sum, not mean)

evolution:
  interval_episodes: 100        # the code's evolution interval (the paper's K = 50)
  # eta 2 (default) as both; a replaced member takes the winner's Adam state (default; the code keeps its
  # own, a quirk the notes say not to copy)

population:
  interaction: shared           # one network per agent, as the code: the default 4 members, each with one
                                # slot of every world of 4 agents

curriculum:
  - stage: stage1               # paper and code stage 1: 20x20 map, 4 agents, 10 dynamic obstacles, goals within
                                # the paper's 7 cells (the code trained with 6 or 7)
