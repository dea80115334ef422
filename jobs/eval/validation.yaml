# A validation suite of the project's own (issue 24): the suite that chooses between trained policies (which
# checkpoint or run to ship), so that no choice is tuned on Table I or the `generated` suite. Its layouts are the
# passage kinds the curriculum trains toward (one-cell corridors, one-cell doors, one-cell aisles) plus a crowd,
# every episode on its own generated map. Episode seeds carry bit 46 like every evaluation seed (no training map
# has it), and its base seed and setting names differ from both reported suites, so no episode here is one of
# theirs (tests/world/test_generators.py checks the seeds of all three suites are disjoint).
#   mapper-pbt eval --suite jobs/eval/validation.yaml --method mapper-code --method run=RUN_DIR ...

name: validation
seed: 1000                 # base seed: not the reported suites' 0
episodes_per_chunk: 5      # 5 episodes per chunk (one remote call), balanced over workers
description: validation layouts (one-cell passages and a crowd) for choosing a policy, disjoint from the reported suites
observation:
  view_radius: 7           # the paper's 7-cell sensing range

settings:                  # 20 episodes each: 20 layouts per setting
  - {name: val_maze31_corridor1_a12_d6, map: "generate:maze?height=31&width=31&corridor=1&loops=0.2..0.5",
     num_agents: 12, num_dynamic: 6, episodes: 20}
  - {name: val_rooms35_door1_a16_d10, map: "generate:rooms?height=35&width=35&room=3..6&door=1",
     num_agents: 16, num_dynamic: 10, episodes: 20}
  - {name: val_warehouse33x45_aisle1_a20_d10, map: "generate:warehouse?height=33&width=45&aisle=1&cross_aisle=1..2",
     num_agents: 20, num_dynamic: 10, episodes: 20}
  - {name: val_random32_a40_d30, map: "generate:random?height=32&width=32&density=0.1..0.2", num_agents: 40,
     num_dynamic: 30, episodes: 20}
