# Table I's settings (jobs/eval/table1.yaml) with one seeded episode each: for tests and quick checks of the
# whole path (about 20 s on 2 cores for lra_star and random together).
#   mapper-pbt eval --suite jobs/eval/table1_small.yaml --method lra_star --method random
# Same names and seeds as table1, so its episode 0 of each setting is table1's episode 0.

name: table1_small
seed: 0                    # as table1: the same episode seeds
episodes_per_chunk: 1      # one episode per chunk: the 8 settings spread over the workers
description: Table I settings with 1 episode each, for tests and quick checks
observation:
  view_radius: 7           # as table1: the paper's 7-cell sensing range

settings:                  # as table1, 1 episode each; the default time limits (4 x the longest A* path) are
                           # short enough already: the longest episode (120x130) is at most ~650 steps
  - {name: 20x20_a15_d10, map: "20_20", num_agents: 15, num_dynamic: 10, goal_range: null, episodes: 1}
  - {name: 20x20_a35_d30, map: "20_20", num_agents: 35, num_dynamic: 30, goal_range: null, episodes: 1}
  - {name: 20x20_a45_d30, map: "20_20", num_agents: 45, num_dynamic: 30, goal_range: null, episodes: 1}
  - {name: 60x65hard_a70_d100, map: "60_65_hard", num_agents: 70, num_dynamic: 100, goal_range: null, episodes: 1}
  - {name: 60x65easy_a70_d100, map: "60_65_easy", num_agents: 70, num_dynamic: 100, goal_range: null, episodes: 1}
  - {name: 60x65hard_a130_d140, map: "60_65_hard", num_agents: 130, num_dynamic: 140, goal_range: null,
     episodes: 1}
  - {name: 60x65easy_a130_d140, map: "60_65_easy", num_agents: 130, num_dynamic: 140, goal_range: null,
     episodes: 1}
  - {name: 120x130_a150_d40, map: "120_130", num_agents: 150, num_dynamic: 40, goal_range: null, episodes: 1}
