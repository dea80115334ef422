# A crowd stage after the doors curriculum (issue 24): `mapper-doors` (jobs/code_doors.yaml with the carrot one cell
# ahead) lost the crowded Table I rows that `mapper-code` held (20x20 with 35 and 45 agents: 0.947 / 0.914 against
# 0.987 / 0.978) and bumps into agents on the hard 60x65 map (4.8 / 11.6 blocked moves per agent-episode, LRA* 0);
# it trained with 12 agents a world, Table I plays 15-150. This stage trains it in crowds: 36 agents and 24 dynamic
# obstacles a world, on small maps as dense as Table I's 20x20 rows and on bigger rooms, aisles and mazes.
#   mapper-pbt train jobs/code_crowd.yaml --init-from mapper-doors --run-id crowd
#   mapper-pbt train jobs/code_crowd.yaml --init-from mapper-doors --set model.mask_occupied_moves=true   # masked
# What differs from jobs/code_doors.yaml: the pool and the crowd; everything else is the doors recipe, acting as
# mapper-doors acts (the carrot one cell ahead, the blocked-move mask). Map seeds carry bit 45, never bit 46
# (seeds.py): no layout is one an evaluation suite plays; no Table I map (20_20, 60_65_*, 120_130) is in the pool.
# What it was measured to do: docs/experiments/code_recipe/README.md, "The crowd stage".

extends: code_stage1.yaml       # the code's world, guidance (carrot), reward table, learner and evolution interval
                                # (100 episodes); its shared population of 4 members, here 9 slots each of a
                                # 36-agent world

env:
  guidance:
    carrot_lookahead: 1         # as mapper-doors trained and acts (the code: 3; docs/deviations.md)

model:
  mask_blocked_moves: true      # as mapper-code and mapper-doors were trained

a2c:
  lr: 1.0e-4                    # fine-tuning, as the doors curriculum
  update_chunk: 2048            # a Monte-Carlo update of 9 slots of 36-agent episodes took 1.9 GB in one pass
                                # (4 runs at once ran out of memory): the same gradient in chunks, 0.74 GB

evolution:
  fitness: success_return       # ranks by success (return as tie-break), as the doors curriculum

curriculum:
  - name: crowd                 # one stage: the run's budget bounds it
    world:
      map_draw: per_episode     # a new layout every episode
      map_pool:
        - "32_32"                                                              # the paper's stage-2 map
        - "generate:random?height=20..26&width=20..26&density=0.1..0.2"          # as dense as Table I's 20x20 rows
        - "generate:rooms?height=30..45&width=30..45&room=4..8&door=1..2"
        - "generate:warehouse?height=30..45&width=30..45&aisle=1..2&cross_aisle=1..2"
        - "generate:maze?height=25..35&width=25..35&corridor=2&loops=0.3..0.5"
      num_agents: 36            # 3 times the doors curriculum's 12
      num_dynamic: 24           # 2 obstacles for every 3 agents, as Table I's 20x20 rows (45 and 30)
      goal_range: null          # goals anywhere, as Table I
