# A second validation suite of the project's own (issue 24): crowds, for choosing after a training stage aimed at
# Table I's crowded rows (jobs/code_crowd.yaml) without tuning on Table I. Its settings stand in for those rows
# without being them: an open 22x22 map as crowded as the 20x20 rows (45 agents, 30 obstacles), and rooms and a
# warehouse of about the hard 60x65 map's size and crowd (100 agents, 100 obstacles). Every episode on its own
# generated map; seeds carry bit 46 like every evaluation seed (no training map has it), and its base seed and
# setting names differ from every other suite's (tests/world/test_generators.py checks all four are disjoint).
#   mapper-pbt eval --suite jobs/eval/validation_crowd.yaml --method mapper-doors --method run=RUN_DIR ...

name: validation_crowd
seed: 2000                 # base seed: not the reported suites' 0, not validation.yaml's 1000
episodes_per_chunk: 5      # 5 episodes per chunk (one remote call), balanced over workers
description: validation crowds (an open small map, large rooms and a warehouse) for choosing a policy
observation:
  view_radius: 7           # the paper's 7-cell sensing range

settings:                  # 20 episodes each: 20 layouts per setting
  - {name: val_crowd_open22_a45_d30, map: "generate:random?height=22&width=22&density=0.0..0.05",
     num_agents: 45, num_dynamic: 30, goal_range: null, episodes: 20}
  - {name: val_crowd_rooms_a100_d100, map: "generate:rooms?height=45..60&width=45..65&room=6..10&door=1..2",
     num_agents: 100, num_dynamic: 100, goal_range: null, episodes: 20}
  - {name: val_crowd_warehouse45x61_a100_d100, map: "generate:warehouse?height=45&width=61&aisle=1..2&cross_aisle=1..2",
     num_agents: 100, num_dynamic: 100, goal_range: null, episodes: 20}
