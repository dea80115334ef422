# `mapper-general` from scratch (issue 12's "instead of it"): the paper's stage 1 (4 agents, 10 dynamic
# obstacles, goals within 7 cells), but every episode on a map drawn from small warehouse, random and rooms
# layouts (16-24 cells a side) beside the paper's 20_20. Then jobs/general.yaml continues from it, as the
# paper's stage 2 continues from its stage 1:
#   mapper-pbt train jobs/general_stage1.yaml --run-id g1
#   mapper-pbt train jobs/general.yaml --init-from results/g1 --run-id general
# Against fine-tuning the shipped `mapper` on jobs/general.yaml (docs/experiments/general/README.md), at the same
# agent-step budget. The value weight is the default 0.5, as jobs/stage1.yaml: stage 1 from scratch learns
# with it (docs/experiments/recipe/README.md). Map seeds: bit 45 set, never bit 46 (no evaluation layout).

curriculum:
  - name: general1          # the only stage
    world:
      map_draw: per_episode  # a new map every episode (the world is 24 x 24; smaller maps padded)
      map_pool:
        - "20_20"            # the paper's stage-1 map, a quarter of the episodes
        - "generate:warehouse?height=16..24&width=16..24&shelf_length=3..6&aisle=1..2&cross_aisle=1..2&margin=1..2&pallets=0..0.02"
        - "generate:random?height=16..24&width=16..24&density=0.05..0.25"
        - "generate:rooms?height=16..24&width=16..24&room=4..6&door=1..2"
      num_agents: 4         # paper stage 1
      num_dynamic: 10       # paper stage 1
      goal_range: 7         # paper stage 1: goals within 7 cells

population:
  interaction: shared       # the paper's population, as jobs/stage1.yaml
