# Layouts no training run uses (issue 12): warehouse-style, random and rooms-and-doors maps at several sizes
# and agent counts, with dynamic obstacles. Every episode is played on its own map: the generated map's seed
# is the episode's seed (no seed= in the specs), and evaluation seeds carry bit 46, which no training world's
# seed has (tests/world/test_generators.py checks both), so no episode's layout is one a policy trained on.
#   mapper-pbt eval --suite jobs/eval/generated.yaml --method lra_star --method mapper --method mapper-general
# Generator parameters: mapper-pbt maps generate KIND --list-params; ranges (LOW..HIGH) are drawn per map.

name: generated
seed: 0                    # base seed of the episode seeds
episodes_per_chunk: 5      # 5 episodes per chunk (one remote call), balanced over workers
description: unseen generated layouts (warehouse, random, rooms, mazes) with dynamic obstacles
observation:
  view_radius: 7           # the paper's 7-cell sensing range

settings:                  # 50 episodes each: 50 layouts per setting
  # the issue's target site: shelves two cells deep in rows, aisles between them, 30 agents, 20 obstacles
  - {name: warehouse41x57_a30_d20, map: "generate:warehouse?height=41&width=57", num_agents: 30,
     num_dynamic: 20, episodes: 50}
  - {name: warehouse25x33_a15_d10, map: "generate:warehouse?height=25&width=33&shelf_length=4..8",
     num_agents: 15, num_dynamic: 10, episodes: 50}
  - {name: warehouse61x81_a60_d40, map: "generate:warehouse?height=61&width=81&shelf_depth=1..2&pallets=0.01..0.04",
     num_agents: 60, num_dynamic: 40, episodes: 50}
  - {name: random37x29_a20_d15, map: "generate:random?height=37&width=29&density=0.15..0.25", num_agents: 20,
     num_dynamic: 15, episodes: 50}
  - {name: random50x50_a40_d30, map: "generate:random?height=50&width=50&density=0.1..0.3", num_agents: 40,
     num_dynamic: 30, episodes: 50}
  - {name: rooms31x31_a15_d10, map: "generate:rooms?height=31&width=31&room=4..6", num_agents: 15,
     num_dynamic: 10, episodes: 50}
  - {name: rooms49x49_a30_d20, map: "generate:rooms?height=49&width=49&room=5..9&door=1..3", num_agents: 30,
     num_dynamic: 20, episodes: 50}
  # corridors one or two cells wide everywhere (the hard 60x65 map's passages as a whole layout; added 2026-12-22)
  - {name: maze41x41_a20_d10, map: "generate:maze?height=41&width=41&corridor=1..2", num_agents: 20,
     num_dynamic: 10, episodes: 50}
