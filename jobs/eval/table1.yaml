# Table I of the paper ("Comparison of success rate over different experiment settings"): every method on the
# same seeded episodes of the six settings.
#   mapper-pbt eval --suite jobs/eval/table1.yaml --method lra_star --method mapper=results/<run_id> ...
# The paper does not say which of its two 60x65 maps each 60x65 row used, so both maps are separate settings.
# Goals are drawn anywhere on the map (no goal range, as in the paper's evaluation) and episodes last the
# world's default time limit (4 x the longest initial A* path, the authors' rule).

name: table1
seed: 0                    # base seed: episode e of setting s is seeded evaluation.episode_seed(0, s, e)
episodes_per_chunk: 4      # 4 episodes per chunk (one remote call): chunks of seconds to a minute, balanced over workers
description: Table I of Liu et al. 2020 (MAPPER), 100 seeded episodes per setting
observation:
  view_radius: 7           # the paper: "a 7-grid sensing range", 15 x 15 x 3 images; other views are refused

settings:                  # the paper's rows, in its order; 100 episodes each (the paper gives no count)
  - {name: 20x20_a15_d10, map: "20_20", num_agents: 15, num_dynamic: 10, goal_range: null, episodes: 100}
  - {name: 20x20_a35_d30, map: "20_20", num_agents: 35, num_dynamic: 30, goal_range: null, episodes: 100}
  - {name: 20x20_a45_d30, map: "20_20", num_agents: 45, num_dynamic: 30, goal_range: null, episodes: 100}
  - {name: 60x65hard_a70_d100, map: "60_65_hard", num_agents: 70, num_dynamic: 100, goal_range: null, episodes: 100}
  - {name: 60x65easy_a70_d100, map: "60_65_easy", num_agents: 70, num_dynamic: 100, goal_range: null, episodes: 100}
  - {name: 60x65hard_a130_d140, map: "60_65_hard", num_agents: 130, num_dynamic: 140, goal_range: null,
     episodes: 100}
  - {name: 60x65easy_a130_d140, map: "60_65_easy", num_agents: 130, num_dynamic: 140, goal_range: null,
     episodes: 100}
  - {name: 120x130_a150_d40, map: "120_130", num_agents: 150, num_dynamic: 40, goal_range: null, episodes: 100}
