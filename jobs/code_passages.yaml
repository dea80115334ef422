# A layout curriculum toward narrow passages (issue 24), for the authors' code's recipe (jobs/code_stage1.yaml
# says what that recipe follows): after (or instead of) the paper's stage 2, three stages of maps drawn per
# episode, ordered from open to tight, the last with corridors and doors one cell wide, as on the hard 60x65 map:
#   mapper-pbt train jobs/code_passages.yaml --init-from results/code2 --run-id passages
# Every map seed is drawn per episode with bit 45 set and never bit 46 (seeds.py), so no layout here is one an
# evaluation suite plays (jobs/eval/generated.yaml's families included); no Table I map is in a pool.
# Stages move on by training success (the best member's mean over a generation) or after 60 generations.

extends: code_stage1.yaml       # the code's world, guidance (carrot), reward table, learner and evolution interval
                                # (100 episodes); its shared population: every member holds slots in every world,
                                # the default 4 members of 3 (the tight stage) to 5 agents each, a cheaper stand-in
                                # for one network per agent (docs/experiments/code_recipe/README.md)

model:
  mask_blocked_moves: true      # the masked variant of the code's recipe (docs/experiments/code_recipe/README.md)

evolution:
  fitness: success_return       # ranks by success, so a member that learns to wait in a corridor instead of
                                # going through it cannot spread (the alert's failure mode on drawn layouts)

curriculum:
  - name: open                  # wide aisles and doors, the paper's 32x32 map
    generations: 60             # at most 60 generations here
    success_threshold: 0.9      # or on once the best member brings 90 % of its agents home
    world:
      map_draw: per_episode     # a new layout every episode
      map_pool:
        - "32_32"
        - "generate:warehouse?height=20..40&width=20..40&aisle=2..3&cross_aisle=2..3"
        - "generate:rooms?height=20..40&width=20..40&room=5..8&door=2..3"
      num_agents: 20            # the paper's stage-2 crowd
      num_dynamic: 15           # fewer than stage 2's 30: a 20x20 rooms map has about 250 free cells
      goal_range: null          # goals anywhere
  - name: doors                 # one-cell doors between rooms, one-cell aisles, two-cell corridors
    generations: 60             # at most 60 generations here
    success_threshold: 0.9      # or on at 90 % success
    world:
      map_draw: per_episode     # a new layout every episode
      map_pool:
        - "generate:rooms?height=20..40&width=20..40&room=3..6&door=1"
        - "generate:warehouse?height=20..40&width=20..40&aisle=1&cross_aisle=1..2"
        - "generate:maze?height=21..41&width=21..41&corridor=2&loops=0.2..0.4"
      num_agents: 16            # fewer than the open stage: doors queue agents
      num_dynamic: 10           # about one obstacle per 30 free cells on a 20x20 rooms map
      goal_range: null          # goals anywhere
  - name: tight                 # one-cell corridors everywhere: only one agent passes at a time
    world:
      map_draw: per_episode     # a new layout every episode
      map_pool:
        - "generate:maze?height=21..41&width=21..41&corridor=1&loops=0.2..0.5"
        - "generate:rooms?height=20..40&width=20..40&room=2..4&door=1"
        - "generate:warehouse?height=20..40&width=20..40&aisle=1&cross_aisle=1&shelf_length=4..8"
      num_agents: 12            # a 21x21 maze of 1-cell corridors has about 220 free cells
      num_dynamic: 6            # few: a blind obstacle in a 1-cell corridor blocks it for both ways
      goal_range: null          # goals anywhere
