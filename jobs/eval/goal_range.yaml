# The paper's Fig. 4 ("Comparison of MAPPER and its variants with different goal sample range"): trained
# models in a 65 x 65 world with 10 agents and 10 dynamic obstacles, success against the goal range.
#   mapper-pbt eval --suite jobs/eval/goal_range.yaml --method mapper=results/<run> --method lra_star ...
# The paper names no map for this figure and none of its bundled maps is 65 x 65, so the map is a random one:
# 65 x 65, 15 % obstacles (the density of the paper's stage-2 training map 32_32, 16 %), from the fixed seed
# 65, so every method and every setting meets the same map (99.9 % of its free cells form one region).
# The goal range is the half-width of the square window around each goal in which its start is drawn.

name: goal_range
seed: 0                    # base seed of the episode seeds
episodes_per_chunk: 10     # 10 small episodes per chunk (each takes well under a second for LRA*)
description: Fig. 4 of Liu et al. 2020 (MAPPER), success against goal range 5..60 on a 65x65 map
observation:
  view_radius: 7           # the paper's 7-cell sensing range

settings:                  # goal range 5, 10, ..., 60 (the figure's x axis); 100 episodes each
  - {name: range05, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 5, episodes: 100}
  - {name: range10, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 10, episodes: 100}
  - {name: range15, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 15, episodes: 100}
  - {name: range20, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 20, episodes: 100}
  - {name: range25, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 25, episodes: 100}
  - {name: range30, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 30, episodes: 100}
  - {name: range35, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 35, episodes: 100}
  - {name: range40, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 40, episodes: 100}
  - {name: range45, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 45, episodes: 100}
  - {name: range50, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 50, episodes: 100}
  - {name: range55, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 55, episodes: 100}
  - {name: range60, map: random, random_height: 65, random_width: 65, random_density: 0.15,
     random_map_seed: 65, num_agents: 10, num_dynamic: 10, goal_range: 60, episodes: 100}
